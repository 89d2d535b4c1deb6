"""Error against run time of the numerical settings, per reference scene.

    python benchmarks/error_vs_runtime.py [--quick] [--sizes 500 2000] [--scenes alpha0 alpha60]
                                          [--cases A B] [--variants NAME ...] [--results FILE]
                                          [--json FILE] [--no-check]
    python benchmarks/error_vs_runtime.py --tables-from FILE ... [--quick] [--results FILE]

The grid's parts can run in separate processes (one per core, ``taskset -c K``, each with
its own ``--json`` log and ``--results`` scratch file); ``--tables-from`` then writes the
tables, the plot and the choice from their logs.

For each scene (N cells, alpha, case): a tightly converged float64 reference (APGD with a
high iteration cap at the faithful explicit scheme, and the same at twice the cap to show
that the answer has stopped changing), then every variant of the grid, each measured as

* wall time of the run (compile apart),
* relative error of Fmax and of delta_crit,
* L2 error of the loading wall's force-displacement curve up to 2 delta_crit or as far as both
  runs went (relative to the reference curve's norm, on the reference's record points),
* the fraction of the bonds broken by the peak (in either run) that are not broken in both.

Writes a table per scene into ``--results`` (between markers, the rest of the file kept), a
log-log Pareto plot of Fmax error against wall time next to it (PNG), and prints the
fastest variant within 1 % on Fmax and 2 % on delta_crit in every scene. ``--quick`` runs a
small grid at N = 80 (tens of minutes); the full grid is hours on a 2-core CPU.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import re
import warnings

import numpy as np

import jaxcrush as jc
from jaxcrush.model.prepare import DT_SAFETY

from _machine import describe_machine

SCENES = {"alpha0": 0.0, "alpha60": math.pi / 3}

def _long_step(**fields) -> jc.Solver:
    """A ``Solver`` whose relaxation may lie beyond APGD's stable 4/3: these variants measure
    where it fails, so its warning is not repeated each time the table is built."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return jc.Solver(**fields)


# name -> (Scene overrides, simulate keyword arguments). Every variant but "default" (the
# library's defaults) changes the paper's explicit scheme with its default solver.
VARIANTS = {
    "default": ({"bond_damping": None}, {}),
    "explicit dashpots": ({}, {}),
    "apgd K=30": ({"solver": jc.Solver(max_iter=30)}, {}),
    "apgd K=50": ({"solver": jc.Solver(max_iter=50)}, {}),
    "apgd K=200": ({"solver": jc.Solver(max_iter=200)}, {}),
    "apgd K=100 relaxation 0.5": ({"solver": jc.Solver(max_iter=100, relaxation=0.5)}, {}),
    "apgd K=500": ({"solver": jc.Solver(max_iter=500)}, {}),
    "apgd K=1000": ({"solver": jc.Solver(max_iter=1000)}, {}),
    "apgd K=300 tol 1e-4": ({"solver": jc.Solver(max_iter=300, tol=1e-4)}, {}),
    "apgd K=2000 tol 1e-5": ({"solver": jc.Solver(max_iter=2000, tol=1e-5)}, {}),
    "apgd K=100 cold start": ({"solver": jc.Solver(max_iter=100, warm_start=False)}, {}),
    "chebyshev K=50": ({"solver": jc.Solver(method="chebyshev", max_iter=50)}, {}),
    "chebyshev K=100": ({"solver": jc.Solver(method="chebyshev", max_iter=100)}, {}),
    "chebyshev K=100 rho=0.999": ({"solver": jc.Solver(method="chebyshev", max_iter=100, spectral_radius=0.999)}, {}),
    "jacobi K=30": ({"solver": jc.Solver(method="jacobi", max_iter=30)}, {}),
    "jacobi K=100": ({"solver": jc.Solver(method="jacobi", max_iter=100)}, {}),
    "jacobi K=100 relaxation 1.0": ({"solver": jc.Solver(method="jacobi", max_iter=100, relaxation=1.0)}, {}),
    "dt 0.5 limit": ({}, {"dt_safety": 0.5}),
    "1 point per face": ({"points_per_face": 1}, {}),
    "3 points per face": ({"points_per_face": 3}, {}),
    "every vertex": ({"points_per_face": 0}, {}),
    "implicit dashpots K=50": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=50)}, {}),
    "implicit dashpots K=100": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=100)}, {}),
    "implicit dashpots K=200": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=200)}, {}),
    "implicit dashpots K=300": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=300)}, {}),
    "implicit dashpots K=500": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=500)}, {}),
    "implicit dashpots K=1000": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=1000)}, {}),
    # Implicit dashpots with the rows' coefficients rounded to float32: K=200 case A's default
    # until 2026-12-24, K=500 case B's, K=300 its candidate and K=1000 (and K=2000, whether
    # K=1000 is converged) its references at N = 2000.
    **{f"implicit dashpots K={k} float32 coefficients": ({"bond_damping": "implicit",
                                                         "solver": jc.Solver(max_iter=k, coefficients="float32")}, {})
       for k in (200, 300, 500, 1000, 2000)},
    # The closing wall points' steps (Solver.wall_multiplicity) and the global restart, which
    # damp case B's growing oscillation of the loading force (RESULTS.md, "The loading force's
    # jitter"); the global restart runs as the XLA program (the fused kernel restarts per point).
    **{f"implicit dashpots K={k} float32 coefficients closing walls{' global' if g else ''}": (
        {"bond_damping": "implicit", "solver": jc.Solver(max_iter=k, coefficients="float32", wall_multiplicity="closing",
                                                         restart="global" if g else "point")}, {})
       for k in (300, 500) for g in (False, True)},
    # A smaller share of each overlap corrected per step (Scene.contact_correction, 0.2 by
    # default): the correction is the spring of that oscillation.
    **{f"implicit dashpots K=500{f32} correction {c:g}": (
        {"bond_damping": "implicit", "solver": jc.Solver(max_iter=500, coefficients="float32" if f32 else "float64"),
         "contact_correction": c}, {}) for c in (0.05, 0.1) for f32 in ("", " float32 coefficients")},
    "implicit dashpots K=500 global": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=500, restart="global")},
                                       {}),
    "implicit dashpots K=300 global": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=300, restart="global")},
                                       {}),
    "implicit dashpots K=200 global": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=200, restart="global")},
                                       {}),
    "implicit dashpots K=500 dt/2": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=500)},
                                     {"dt_safety": DT_SAFETY / 2}),
    "implicit dashpots K=500 dt/4": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=500)},
                                     {"dt_safety": DT_SAFETY / 4}),
    "implicit dashpots K=200 dt/2": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=200)},
                                     {"dt_safety": DT_SAFETY / 2}),
    "implicit dashpots K=200 dt/4": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=200)},
                                     {"dt_safety": DT_SAFETY / 4}),
    # theta = 1/2: the Stormer-Verlet drift-kick-drift (second order for the springs).
    "implicit dashpots K=500 theta 0.5": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=500),
                                           "theta": 0.5}, {}),
    "implicit dashpots K=200 theta 0.5": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=200),
                                           "theta": 0.5}, {}),
    "implicit dashpots K=500 theta 0.5 dt/2": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=500),
                                                "theta": 0.5}, {"dt_safety": DT_SAFETY / 2}),
    "compliant contacts kappa=100": ({"contact_stiffness": 100.0}, {}),
    "compliant contacts kappa=1e4": ({"contact_stiffness": 1e4}, {}),
    # Compliant face contacts make case B's frictional solve of a step converge (rigid, it does
    # not: RESULTS.md, "One step from a snapshot").
    "implicit dashpots K=500 kappa=1e3": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=500),
                                           "contact_stiffness": 1e3}, {}),
    "implicit dashpots K=500 kappa=1e4": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=500),
                                           "contact_stiffness": 1e4}, {}),
    "implicit dashpots K=500 kappa=1e5": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=500),
                                           "contact_stiffness": 1e5}, {}),
    "implicit dashpots K=200 kappa=1e3": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=200),
                                           "contact_stiffness": 1e3}, {}),
    # Implicit springs (Scene.bond_springs): the default step is IMPLICIT_SPRINGS_STEP (4) x the
    # springs' explicit limit; "dt/2" halves it.
    "implicit springs": ({"bond_damping": "implicit", "bond_springs": "implicit"}, {}),
    **{f"implicit springs K={k}{tag}": ({"bond_damping": "implicit", "bond_springs": "implicit",
                                         "solver": jc.Solver(max_iter=k)}, kwargs)
       for k in (200, 300, 400, 500, 600, 800, 1000) for tag, kwargs in (("", {}), (" dt/2", {"dt_safety": DT_SAFETY / 2}))},
    # Fewer iterations with a longer step (Solver.relaxation above APGD's 1; RESULTS.md, "Case A:
    # fewer iterations with a longer step"), with the rows' coefficients in float32 (" f32").
    **{f"implicit dashpots K={k} relaxation {r}{tag}": ({"bond_damping": "implicit", "solver": _long_step(
        max_iter=k, relaxation=r, coefficients=c)}, {})
       for k in (25, 35, 50, 100, 200, 300) for r in (1.3, 1.5, 1.7, 1.9) for tag, c in (("", "float64"), (" f32", "float32"))},
    # The wall points' step shared by their cell's closing points only (Solver.wall_multiplicity;
    # RESULTS.md, "The wall points' multiplicity").
    **{f"implicit dashpots K={k}{r} closing walls{tag}": ({"bond_damping": "implicit", "solver": jc.Solver(
        max_iter=k, wall_multiplicity="closing", coefficients=c, **({"relaxation": 1.3} if r else {}))}, {})
       for k in (50, 70, 100, 200, 300, 500) for r in ("", " relaxation 1.3") for tag, c in (("", "float64"), (" f32", "float32"))},
    "implicit dashpots K=25": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=25)}, {}),
    "implicit dashpots K=50 jacobi": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=50, method="jacobi")}, {}),
    "implicit dashpots K=50 global restart": ({"bond_damping": "implicit",
                                               "solver": jc.Solver(max_iter=50, restart="global")}, {}),
    # The stiffest cells made heavier for an s times longer step (Scene.mass_scaling; RESULTS.md,
    # "Mass scaling"), on the case's defaults.
    **{f"default mass scaling {s:g}": ({"bond_damping": None, "mass_scaling": s}, {}) for s in (1.5, 2, 3)},
    # Each case's default with float32 coefficients (case B: the N = 2000 references above),
    # mass-scaled.
    "implicit dashpots K=500 float32 coefficients mass scaling 2": (
        {"bond_damping": "implicit", "solver": jc.Solver(max_iter=500, coefficients="float32"), "mass_scaling": 2.0}, {}),
    "implicit dashpots K=70 relaxation 1.3 closing walls f32 mass scaling 2": (
        {"bond_damping": "implicit", "solver": jc.Solver(max_iter=70, relaxation=1.3, wall_multiplicity="closing",
                                                         coefficients="float32"), "mass_scaling": 2.0}, {}),
    "float32": ({"dtype": "float32"}, {}),
    "implicit dashpots K=500 float32": ({"bond_damping": "implicit", "solver": jc.Solver(max_iter=500),
                                         "dtype": "float32"}, {}),
}
QUICK_VARIANTS = ("default", "explicit dashpots", "apgd K=50", "apgd K=200", "chebyshev K=50", "chebyshev K=100", "jacobi K=100",
                  "apgd K=100 cold start", "3 points per face", "implicit dashpots K=100",
                  "implicit dashpots K=200", "implicit dashpots K=300", "compliant contacts kappa=100", "float32")
BEGIN, END = "<!-- error_vs_runtime: begin -->", "<!-- error_vs_runtime: end -->"


def make_scene(alpha: float, case: str, **overrides) -> jc.Scene:
    overrides = {"bond_damping": "explicit", **overrides}
    if alpha == 0:
        return jc.Scene.diametral(case, **overrides)
    return jc.Scene.three_contacts(alpha, case, **overrides)


def run(tess, scene, **kwargs) -> jc.Result:
    return jc.simulate(tess, scene, max_displacement=6e-3, stop_after_peak=0.5, progress=False, **kwargs)


def broken_by_peak(res) -> np.ndarray:
    peak = int(np.argmax(res.wall_normal_force[:, 0]))
    step_at = (peak + 1) * res.record_every
    return (res.bond_break_step >= 0) & (res.bond_break_step < step_at)


def compare(res, ref) -> dict:
    # Up to 2 delta_crit, or as far as both runs went (a run stops once its force has
    # dropped far enough after the peak).
    end = min(2 * ref.delta_crit, res.top_displacement[-1], ref.top_displacement[-1])
    upto = ref.top_displacement <= end
    x, f_ref = ref.top_displacement[upto], ref.wall_normal_force[upto, 0]
    f = np.interp(x, res.top_displacement, res.wall_normal_force[:, 0])
    a, b = broken_by_peak(res), broken_by_peak(ref)
    union = np.sum(a | b)
    return dict(
        fmax_error=res.fmax / ref.fmax - 1,
        delta_error=res.delta_crit / ref.delta_crit - 1,
        curve_error=float(np.sqrt(np.sum((f - f_ref) ** 2) / np.sum(f_ref**2))),
        broken_differ=float(np.sum(a ^ b) / union) if union else 0.0,
    )


def measure(tess, alpha, case, variants, reference_iterations, log, check=True):
    """The rows of one scene: reference, check (unless ``check=False``), then each variant,
    logged as they finish."""
    rows = []
    ref_scene = make_scene(alpha, case, solver=jc.Solver(max_iter=reference_iterations))
    ref = run(tess, ref_scene)
    rows.append(dict(variant=f"reference: apgd K={reference_iterations}", wall_s=ref.wall_time,
                     steps=ref.steps, fmax=ref.fmax, delta_crit=ref.delta_crit,
                     fmax_error=0.0, delta_error=0.0, curve_error=0.0, broken_differ=0.0))
    log(rows[-1])
    if check:
        res = run(tess, make_scene(alpha, case, solver=jc.Solver(max_iter=2 * reference_iterations)))
        rows.append(dict(variant=f"check: apgd K={2 * reference_iterations}", wall_s=res.wall_time,
                         steps=res.steps, fmax=res.fmax, delta_crit=res.delta_crit, **compare(res, ref)))
        log(rows[-1])
    for name in variants:
        overrides, kwargs = VARIANTS[name]
        res = run(tess, make_scene(alpha, case, **overrides), **kwargs)
        row = dict(variant=name, wall_s=res.wall_time, steps=res.steps, fmax=res.fmax,
                   delta_crit=res.delta_crit, status=res.status, **compare(res, ref))
        rows.append(row)
        log(row)
    return rows


def variant_rows(rows):
    """The rows of a scene other than its reference and check."""
    return [r for r in rows if not r["variant"].startswith(("reference:", "check:"))]


def table(rows) -> str:
    ref_time = rows[0]["wall_s"]
    lines = ["| variant | run s | speed-up | steps | Fmax | Fmax error | delta_crit error | curve L2 error "
             "| broken bonds differ |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['wall_s']:.1f} | {ref_time / r['wall_s']:.1f} | {r['steps']} | "
                     f"{r['fmax']:.4e} | {100 * r['fmax_error']:+.2f} % | {100 * r['delta_error']:+.2f} % | "
                     f"{100 * r['curve_error']:.2f} % | {100 * r['broken_differ']:.0f} % |")
    return "\n".join(lines)


def choose(results) -> str | None:
    """The fastest variant (summed wall time) within 1 % on Fmax and 2 % on delta_crit in
    every scene."""
    names = [r["variant"] for r in variant_rows(next(iter(results.values())))]
    ok = []
    for name in names:
        rows = [next(r for r in rows if r["variant"] == name) for rows in results.values()]
        if all(abs(r["fmax_error"]) <= 0.01 and abs(r["delta_error"]) <= 0.02 for r in rows):
            ok.append((sum(r["wall_s"] for r in rows), name))
    return min(ok)[1] if ok else None


def pareto_plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for key, rows in results.items():
        t = [r["wall_s"] for r in variant_rows(rows)]
        e = [max(abs(r["fmax_error"]), 1e-5) for r in variant_rows(rows)]
        ax.loglog(t, e, "o", label=key)
        for r, ti, ei in zip(variant_rows(rows), t, e):
            ax.annotate(r["variant"], (ti, ei), fontsize=6)
    ax.axhline(0.01, color="gray", lw=0.8, ls="--")
    ax.set_xlabel("wall time of the run [s]")
    ax.set_ylabel("|relative error of Fmax|")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def write_results(path: pathlib.Path, text: str):
    old = path.read_text() if path.exists() else ""
    block = f"{BEGIN}\n{text}\n{END}"
    if BEGIN in old and END in old:
        new = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: block, old, flags=re.S)
    else:
        new = old.rstrip() + "\n\n" + block + "\n"
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(new)
    tmp.replace(path)  # atomic: a failure never leaves a half-written file


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="N = 80, a few variants, reference K = 500 (case B 2000)")
    ap.add_argument("--reference-iterations", type=int, default=None,
                    help="default 1000 (500 with --quick) in case A, 2000 in case B")
    ap.add_argument("--sizes", type=int, nargs="+")
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--cases", nargs="+", default=["A", "B"], choices=["A", "B"])
    ap.add_argument("--variants", nargs="+", choices=list(VARIANTS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-check", action="store_true",
                    help="skip the run at twice the reference's iterations (shown converged at smaller N)")
    ap.add_argument("--results", default=str(pathlib.Path(__file__).with_name("RESULTS.md")))
    ap.add_argument("--json", default=None, help="append one JSON line per run to this file")
    ap.add_argument("--tables-from", nargs="+", default=None,
                    help="write the tables from these --json logs instead of running")
    args = ap.parse_args()
    sizes = args.sizes or ([80] if args.quick else [500, 2000])
    variants = args.variants or (QUICK_VARIANTS if args.quick else tuple(VARIANTS))
    for name in variants:
        if name not in VARIANTS:
            raise SystemExit(f"unknown variant {name!r}; choose from {sorted(VARIANTS)}")
    machine = describe_machine()
    print(machine, flush=True)

    results = {}
    if args.tables_from:
        for path in args.tables_from:
            for line in pathlib.Path(path).read_text().splitlines():
                row = json.loads(line)
                results.setdefault(row.pop("scene"), []).append(row)
        machine = f"# {next(iter(results.values()))[0].pop('machine')}"
    for n in [] if args.tables_from else sizes:
        tess = jc.tessellate_cylinder(n, seed=args.seed)
        for scene in args.scenes:
            for case in args.cases:
                key = f"N={n} {scene} case {case}"
                print(f"## {key}", flush=True)

                def log(row, key=key):
                    print(json.dumps(row), flush=True)
                    if args.json:
                        with open(args.json, "a") as f:
                            f.write(json.dumps({"scene": key, "machine": machine.lstrip("# "), **row}) + "\n")

                # Case B's frictional network needs more: its default is 1000, and at N = 500 that
                # is within 0.4 % of 2000 where 500 is 3.5 % off (benchmarks/RESULTS.md).
                ref_k = args.reference_iterations or (2000 if case == "B" else 500 if args.quick else 1000)
                results[key] = measure(tess, SCENES[scene], case, variants, ref_k, log, check=not args.no_check)
    for rows in results.values():
        for r in rows:
            r.pop("machine", None)
    chosen = choose(results)
    png = pathlib.Path(args.results).with_name("error_vs_runtime.png")
    pareto_plot(results, png)
    text = [f"## Error against run time (`benchmarks/error_vs_runtime.py{' --quick' if args.quick else ''}`)",
            "", machine.lstrip("# "), "",
            "Reference (first row of each table): float64, the faithful explicit scheme, APGD with a "
            f"high iteration cap; the check row doubles the cap. Pareto plot: `{png.name}`.", ""]
    for key, rows in results.items():
        text += [f"### {key}", "", table(rows), ""]
    text.append(f"Fastest setting within 1 % on Fmax and 2 % on delta_crit everywhere: **{chosen}**." if chosen else
                "No setting (the default included) is within 1 % on Fmax and 2 % on delta_crit in every scene.")
    write_results(pathlib.Path(args.results), "\n".join(text))
    print(f"chosen default: {chosen}")


if __name__ == "__main__":
    main()
