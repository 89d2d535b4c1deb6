"""Numerical settings judged on an ensemble of replicate tessellations, paired per seed.

    python benchmarks/ensemble_accuracy.py --cells 500 --scene alpha60 --case B --seeds 0 1 2 3 4 \
        --variants "apgd K=1000" "implicit dashpots K=500" ... --json LOG [--max-displacement 2e-3]
    python benchmarks/ensemble_accuracy.py --tables-from LOG ... [--reference "apgd K=1000"]

A single run of a frictional scene is chaotic (round-off moves Fmax by several % at N = 80), so
one seed cannot rank settings. Each (seed, variant) is run once with ``error_vs_runtime.py``'s
scenes and run control (the variants are its ``VARIANTS``) and logged as one JSON line with its
curve up to the stop, so that parts run in separate processes (one per core, ``taskset -c K``)
and a killed run loses only the member in progress (members already in ``--json`` are skipped).

``--tables-from`` pairs every variant with the reference on the same seed and prints, per
variant: the mean over seeds of the relative Fmax and delta_crit differences with their
standard error, the largest one, the mean curve L2 difference up to 2 delta_crit, steps and
wall time per run, and, as the yardsticks, the reference's replicate scatter (standard deviation
over seeds) and the round-off scatter (any variant as "NAME V x (1 + 1e-12)": the same
setting with the wall speed perturbed in the 12th digit, which changes nothing physical;
"NAME V x 2" runs it at twice the paper's wall speed: is the loading quasi-static?). The
"force jitter" column is the loading force's record-to-record noise before the peak relative to
Fmax (``jitter``: an unconverged contact solve shows as noise, which biases the largest record,
Fmax, up); ``--window W`` takes Fmax and delta_crit from a W-record moving mean instead.
"""

from __future__ import annotations

import argparse
import pathlib
import re

import numpy as np

import jaxcrush as jc
from jaxcrush._result import force_jitter, moving_mean

from _log import append_row, read_rows
from _machine import describe_machine
from error_vs_runtime import SCENES, VARIANTS, broken_by_peak, make_scene


PERTURBED = " V x (1 + 1e-12)"  # the suffix of a variant's round-off twin


def setting(name, case):
    """``(scene overrides, simulate kwargs)`` of a variant: a name of ``error_vs_runtime.VARIANTS``,
    optionally followed by ``" V x F"``: the same setting with the wall speed times F (a number,
    or ``(1 + 1e-12)``: the round-off twin, whose difference is round-off amplified, nothing
    physical)."""
    base, _, factor = name.partition(" V x ")
    if base not in VARIANTS:
        raise SystemExit(f"unknown variant {base!r}; choose from {sorted(VARIANTS)}, optionally + ' V x F'")
    overrides, kwargs = VARIANTS[base]
    if not factor:
        return overrides, kwargs
    try:
        f = 1 + 1e-12 if factor == "(1 + 1e-12)" else float(factor)
    except ValueError:
        raise SystemExit(f"variant {name!r}: the wall-speed factor must be a number or (1 + 1e-12)") from None
    if not f > 0:
        raise SystemExit(f"variant {name!r}: the wall-speed factor must be > 0, got {f}")
    return overrides, {**kwargs, "params": jc.Params.for_case(case, velocity=jc.Params.velocity * f)}


def member(tess, alpha, case, name, max_displacement, checkpoint=None):
    overrides, kwargs = setting(name, case)
    scene = make_scene(alpha, case, **overrides)
    res = jc.simulate(tess, scene, max_displacement=max_displacement,
                      stop_after_peak=0.5, progress=False, checkpoint=checkpoint, checkpoint_every=1, **kwargs)
    return dict(variant=name, fmax=res.fmax, delta_crit=res.delta_crit, steps=res.steps, dt=res.dt,
                max_iter=scene.solver.max_iter, relaxation=scene.solver.relaxation,
                wall_s=res.wall_time, compile_s=res.compile_time, status=res.status,
                max_penetration=float(np.max(res.max_penetration)),
                top_displacement=res.top_displacement.tolist(), force=res.wall_normal_force[:, 0].tolist(),
                broken_by_peak=np.flatnonzero(broken_by_peak(res)).tolist())


def solver_of(name, case, scene_name):
    """``(max_iter, relaxation)`` of a variant's solver in today's code."""
    overrides, _ = setting(name, case)
    solver = make_scene(SCENES[scene_name], case, **overrides).solver
    return solver.max_iter, solver.relaxation


def run_members(args):
    done = {(r["cells"], r["scene"], r["case"], r["seed"], r["variant"]): r for r in read_rows(args.json)}
    # A log's member is skipped only if today's variant runs the solver it ran (a default that has
    # changed since, e.g. case A's APGD 200 -> 100 at relaxation 1.3 on 2026-12-24, is refused).
    for name in args.variants:
        today = solver_of(name, args.case, args.scene)
        for key, r in done.items():
            if key[:3] == (args.cells, args.scene, args.case) and key[4] == name and \
                    (r["max_iter"], r.get("relaxation", today[1])) != today:
                raise SystemExit(f"{args.json} holds {name!r} for seed {key[3]} with APGD {r['max_iter']} at "
                                 f"relaxation {r.get('relaxation', 'unlogged')}, today's {name!r} is {today}: name "
                                 "a variant of fixed settings, or log to another file")
    machine = describe_machine().lstrip("# ")
    print(machine, flush=True)
    for seed in args.seeds:
        tess = jc.tessellate_cylinder(args.cells, seed=seed)
        for name in args.variants:
            key = (args.cells, args.scene, args.case, seed, name)
            if key in done:
                continue
            checkpoint = None
            if args.checkpoints:
                tag = re.sub(r"[^A-Za-z0-9.=-]+", "_", name)
                checkpoint = pathlib.Path(args.checkpoints) / f"N{args.cells}_{args.scene}_{args.case}_seed{seed}_{tag}.h5"
            row = member(tess, SCENES[args.scene], args.case, name, args.max_displacement, checkpoint)
            row = dict(cells=args.cells, scene=args.scene, case=args.case, seed=seed, machine=machine, **row)
            append_row(args.json, row)
            print(f"seed {seed} {name}: Fmax {row['fmax']:.4e} delta_crit {row['delta_crit']:.3e} "
                  f"{row['steps']} steps {row['wall_s']:.0f} s {row['status']}", flush=True)


def paired(run, ref) -> dict:
    """Differences of ``run`` from ``ref`` (same seed): Fmax, delta_crit, the loading curve up to
    2 delta_crit of the reference (or as far as both went), the bonds broken by the peak."""
    x_ref, f_ref = np.asarray(ref["top_displacement"]), np.asarray(ref["force"])
    x, f = np.asarray(run["top_displacement"]), np.asarray(run["force"])
    upto = x_ref <= min(2 * ref["delta_crit"], x[-1], x_ref[-1])
    g = np.interp(x_ref[upto], x, f)
    a, b = set(run["broken_by_peak"]), set(ref["broken_by_peak"])
    return dict(fmax=run["fmax"] / ref["fmax"] - 1, delta=run["delta_crit"] / ref["delta_crit"] - 1,
                curve=float(np.sqrt(np.sum((g - f_ref[upto]) ** 2) / np.sum(f_ref[upto] ** 2))),
                broken=len(a ^ b) / max(len(a | b), 1))


def jitter(row) -> float:
    """The loading force's record-to-record noise before the peak, relative to Fmax
    (``jaxcrush._result.force_jitter``)."""
    x = np.asarray(row["top_displacement"])
    return force_jitter(x, np.asarray(row["force"]), int(np.searchsorted(x, row["delta_crit"])))


def windowed(row, window) -> dict:
    """``row`` with Fmax and delta_crit taken from the centred moving mean of ``window`` records
    of its loading force (``jaxcrush._result.moving_mean``; 1: the records themselves)."""
    f = moving_mean(np.asarray(row["force"]), window)
    at = int(np.argmax(f))
    return dict(row, fmax=float(f[at]), delta_crit=float(np.asarray(row["top_displacement"])[at]))


def per_displacement(row, what) -> float:
    """``what`` ("steps", "wall_s" or "work": steps x iterations) per 1e-3 d of loading."""
    amount = row["steps"] * row["max_iter"] if what == "work" else row[what]
    return amount / (row["top_displacement"][-1] / 1e-3)


def roundoff(rows) -> list[str]:
    """The round-off scatter: each "X V x (1 + 1e-12)" variant against X on the same seeds
    (standard deviation and largest of the relative differences)."""
    out = []
    for twin in dict.fromkeys(r["variant"] for r in rows if r["variant"].endswith(PERTURBED)):
        base = {r["seed"]: r for r in rows if r["variant"] == twin[:-len(PERTURBED)]}
        pairs = [(r, base[r["seed"]]) for r in rows if r["variant"] == twin and r["seed"] in base]
        if len(pairs) < 2:
            continue
        text = []
        for key, name in (("fmax", "Fmax"), ("delta_crit", "delta_crit")):
            d = 100 * np.array([a[key] / b[key] - 1 for a, b in pairs])
            text.append(f"{name} sd {np.sqrt(np.mean(d ** 2)):.2f} % (largest {d[np.argmax(abs(d))]:+.2f} %)")
        out.append(f"Round-off scatter ({twin!r} against {twin[:-len(PERTURBED)]!r}, {len(pairs)} seeds): "
                   + ", ".join(text))
    return out


def mean_se(values) -> str:
    v = 100 * np.asarray(values)
    se = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
    return f"{v.mean():+.2f} +- {se:.2f} %"


def tables(rows, reference, window=1) -> str:
    lines = []
    if window > 1:
        lines += [f"Fmax and delta_crit from the {window}-record moving mean of the loading force.", ""]
    rows = [windowed(r, window) for r in rows]
    for scene in sorted({(r["cells"], r["scene"], r["case"]) for r in rows}):
        mine = [r for r in rows if (r["cells"], r["scene"], r["case"]) == scene]
        refs = {r["seed"]: r for r in mine if r["variant"] == reference}
        if not refs:
            continue
        fm = np.array([r["fmax"] for r in refs.values()])
        dc = np.array([r["delta_crit"] for r in refs.values()])
        lines += [f"N = {scene[0]}, {scene[1]}, case {scene[2]}; reference {reference!r} on seeds "
                  f"{sorted(refs)}: Fmax {fm.mean():.4e} (replicate scatter {100 * fm.std(ddof=1) / fm.mean():.1f} %), "
                  f"delta_crit {dc.mean():.3e} ({100 * dc.std(ddof=1) / dc.mean():.1f} %)"
                  if len(refs) > 1 else f"N = {scene[0]}, {scene[1]}, case {scene[2]}; reference {reference!r} on seed {sorted(refs)}",
                  "", "| variant | seeds | Fmax difference | largest | delta_crit difference | largest | curve L2 | "
                  "broken by the peak differ | force jitter | dt | steps per 1e-3 d | iteration-steps per 1e-3 d | "
                  "s per 1e-3 d | speed-up |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for name in dict.fromkeys(r["variant"] for r in mine):
            runs = [r for r in mine if r["variant"] == name and r["seed"] in refs]
            if not runs:
                continue
            d = [paired(r, refs[r["seed"]]) for r in runs]
            # Runs stop at different displacements (the force drop or the cap): costs per unit
            # of loading; the speed-up from the iteration-steps (wall times on a shared machine
            # are noisier).
            steps, work, secs = (np.mean([per_displacement(r, k) for r in runs]) for k in ("steps", "work", "wall_s"))
            ref_work = np.mean([per_displacement(refs[r["seed"]], "work") for r in runs])
            big = lambda k: 100 * max((x[k] for x in d), key=abs)  # noqa: E731
            lines.append(f"| {name} | {len(runs)} | {mean_se([x['fmax'] for x in d])} | {big('fmax'):+.2f} % | "
                         f"{mean_se([x['delta'] for x in d])} | {big('delta'):+.2f} % | "
                         f"{100 * np.mean([x['curve'] for x in d]):.2f} % | {100 * np.mean([x['broken'] for x in d]):.0f} % | "
                         f"{100 * np.mean([jitter(r) for r in runs]):.2f} % | {np.mean([r['dt'] for r in runs]):.4f} | {steps:.0f} | {work:.3g} | {secs:.0f} | "
                         f"{ref_work / work:.1f} |")
        lines += [""] + roundoff(mine) + [""]
    machines = sorted({r["machine"] for r in rows})
    return "\n".join(lines + ["Machines: " + "; ".join(machines)])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, default=500)
    ap.add_argument("--scene", default="alpha60", choices=list(SCENES))
    ap.add_argument("--case", default="B", choices=["A", "B"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--variants", nargs="+", default=["apgd K=1000"], metavar="VARIANT",
                    help="names of error_vs_runtime.VARIANTS, each optionally + ' V x F' (the wall speed "
                         "times F; '" + PERTURBED.strip() + "': the round-off twin)")
    ap.add_argument("--max-displacement", type=float, default=6e-3,
                    help="stop here at the latest (d); runs also stop at 50 %% of Fmax after the peak")
    ap.add_argument("--json", help="the log: one JSON line per member, appended; members in it are skipped")
    ap.add_argument("--checkpoints", default=None,
                    help="a folder: each member checkpoints its run there after every chunk and resumes it "
                         "if interrupted (a resumed member's wall_s counts its last part only)")
    ap.add_argument("--tables-from", nargs="+", help="print the tables from these logs instead of running")
    ap.add_argument("--reference", default="apgd K=1000", help="the variant the others are paired with")
    ap.add_argument("--window", type=int, default=1,
                    help="with --tables-from: Fmax and delta_crit from the moving mean of this many records of "
                         "the loading force (1: the records, the library's Fmax)")
    args = ap.parse_args()
    if args.tables_from:
        rows = read_rows(args.tables_from)
        print(tables(rows, args.reference, args.window))
    elif not args.json:
        raise SystemExit("--json LOG is needed to run members (or --tables-from LOG to tabulate)")
    else:
        for name in args.variants:
            setting(name, args.case)  # an unknown name stops here, before any run
        run_members(args)


if __name__ == "__main__":
    main()
