"""The loading force's oscillation under a truncated contact solve, continued from a snapshot.

    python benchmarks/oscillation_probe.py --cells 2000 --scene alpha0 --case B --seed 0 --at 7e-4 \
        --steps 150 --settings "" "max_iter=1000" "wall_multiplicity=closing" --json LOG
    python benchmarks/oscillation_probe.py --tables-from LOG

Where a case-B run's recorded force jitters (``jaxcrush.Result.force_jitter``), the force at
every step is an oscillation of the grain between the platens that grows with the load. To
judge a setting on it without running whole runs: the run of ``--base`` (a name of
``error_vs_runtime.VARIANTS``) goes to ``--at`` d with a record at every step (its per-step
force is logged: the oscillation before the snapshot), its state is kept in ``--snapshots``, and
each of ``--settings`` continues it ``--steps`` steps with ``jaxcrush.step``. A setting is
space-separated ``key=value`` pairs: fields of the base's ``Solver`` (``max_iter=1000``,
``wall_multiplicity=closing``, ``restart=global``, ...), of its ``Scene`` (``bond_forces=energy``,
``contact_correction=0.05``)
or ``extrapolate=g``: every step's warm start becomes ``P_n + g (P_n - P_n-1)`` (a probe only,
not in the library); "" is the base itself. Logged per setting: the loading force at every step
and, in the tables, its oscillation (the rms about a straight line over the last 100 steps,
relative to their mean), the ratio of that rms over the last 50 steps to the first 50 (> 1: the
oscillation grows), its period in steps (the spectrum's peak) and the time per step.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

import jaxcrush as jc
from jaxcrush.dynamics.state import State

from _log import append_row, read_rows
from _machine import describe_machine
from error_vs_runtime import SCENES, VARIANTS, make_scene


def _value(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def scene_of(args, setting: str) -> tuple[jc.Scene, float]:
    """The scene of ``setting`` on the base, and its warm-start extrapolation ``g`` (0: none)."""
    overrides = dict(VARIANTS[args.base][0])
    solver = overrides.get("solver", jc.default_solver(args.case))
    changes = dict(pair.split("=", 1) for pair in setting.split())
    g = float(changes.pop("extrapolate", 0.0))
    fields = {f.name: f for f in dataclasses.fields(solver)}
    typed = {k: type(getattr(solver, k))(v) for k, v in changes.items() if k in fields}
    overrides["solver"] = dataclasses.replace(solver, **typed)
    overrides.update({k: _value(v) for k, v in changes.items() if k not in fields})
    return make_scene(SCENES[args.scene], args.case, **overrides), g


def snapshot_path(args) -> pathlib.Path:
    return (pathlib.Path(args.snapshots)
            / f"N{args.cells}_{args.scene}_{args.case}_seed{args.seed}_{args.base.replace(' ', '_')}_at{args.at:g}.npz")


def snapshot(args, tess) -> tuple[dict, dict]:
    """``(state arrays, log row)`` of the base run at ``--at`` d (one record per step), from
    ``--snapshots`` if it holds it."""
    path = snapshot_path(args)
    scene, _ = scene_of(args, "")
    if path.exists():
        with np.load(path) as data:
            return {k: data[k] for k in data.files}, None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # one record per step is asked for; the jitter is the point
        res = jc.simulate(tess, scene, max_displacement=args.at, stop_after_peak=None, record_interval=1e-12,
                          progress=False)
    state = {f.name: np.asarray(getattr(res.state, f.name)) for f in dataclasses.fields(res.state)}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")  # another process may be waiting for it
    np.savez(tmp, **state)
    tmp.replace(path)
    return state, dict(setting="snapshot run", steps=res.steps, dt=res.dt, s_per_step=res.wall_time / res.steps,
                       top_displacement=res.top_displacement.tolist(), force=res.wall_normal_force[:, 0].tolist())


def continue_from(args, tess, saved: dict, setting: str) -> dict:
    scene, g = scene_of(args, setting)
    model, params, fresh = jc.init(tess, scene)
    state = State(**{k: jnp.asarray(v, dtype=getattr(fresh, k).dtype) for k, v in saved.items()})

    def body(carry, _):
        s, previous = carry
        s, info = jc.step(scene, model, params, s)
        now = (s.face_impulse, s.wall_impulse, s.bond_impulse)
        if g:
            s = dataclasses.replace(s, **{name: p + g * (p - q) for name, p, q in
                                          zip(("face_impulse", "wall_impulse", "bond_impulse"), now, previous)})
        return (s, now), info.wall_impulse

    run = jax.jit(lambda s: jax.lax.scan(body, (s, (s.face_impulse, s.wall_impulse, s.bond_impulse)), None,
                                         length=args.steps)[1]).lower(state).compile()
    t0 = time.perf_counter()
    impulse = np.asarray(run(state))
    wall = time.perf_counter() - t0
    # The wall's normal is the y axis in these scenes; the impulse on the grain over the step.
    force = np.abs(impulse[:, 0, 1]) / float(model.dt)
    return dict(setting=setting or "base", steps=args.steps, dt=float(model.dt), s_per_step=wall / args.steps,
                force=force.tolist())


def measures(force) -> dict:
    f = np.asarray(force)

    def rms(part):
        k = np.arange(len(part))
        return float(np.std(part - np.polyval(np.polyfit(k, part, 1), k)))

    tail = f[-100:]
    k = np.arange(len(tail))
    spectrum = np.abs(np.fft.rfft(tail - np.polyval(np.polyfit(k, tail, 1), k)))
    period = len(tail) / max(1, int(np.argmax(spectrum[1:])) + 1)
    return dict(oscillation=rms(tail) / float(np.mean(tail)), growth=rms(f[-50:]) / rms(f[:50]), period=period)


def tables(rows) -> str:
    lines = []
    for key in dict.fromkeys((r["cells"], r["scene"], r["case"], r["seed"], r["base"], r["at"]) for r in rows):
        mine = [r for r in rows if (r["cells"], r["scene"], r["case"], r["seed"], r["base"], r["at"]) == key]
        lines += [f"N = {key[0]}, {key[1]}, case {key[2]}, seed {key[3]}; base {key[4]!r}, snapshot at {key[5]:g} d", "",
                  "| setting | steps | oscillation (last 100 steps) | growth (last 50 / first 50) | period, steps | "
                  "mean force | s per step |", "|---|---|---|---|---|---|---|"]
        for r in mine:
            if r["setting"] == "snapshot run":
                x, f = np.asarray(r["top_displacement"]), np.asarray(r["force"])
                parts = [(a, b, measures(f[(x >= a) & (x < b)])["oscillation"]) for a, b in
                         zip(np.arange(0.2, key[5] * 1e3 - 1e-9, 0.1) * 1e-3, np.arange(0.3, key[5] * 1e3 + 1e-9, 0.1) * 1e-3)
                         if np.sum((x >= a) & (x < b)) >= 50]
                lines.append(f"| (the base run to the snapshot, per 1e-4 d: "
                             + ", ".join(f"{a:.1e}-{b:.1e} d {o:.1%}" for a, b, o in parts) + f") | {r['steps']} | | | | | "
                             f"{r['s_per_step']:.2f} |")
                continue
            m = measures(r["force"])
            lines.append(f"| {r['setting']} | {r['steps']} | {m['oscillation']:.1%} | {m['growth']:.2f} | "
                         f"{m['period']:.0f} | {np.mean(r['force'][-100:]):.4g} | {r['s_per_step']:.2f} |")
        lines.append("")
    return "\n".join(lines + ["Machines: " + "; ".join(sorted({r["machine"] for r in rows}))])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=2000)
    ap.add_argument("--scene", default="alpha0", choices=list(SCENES))
    ap.add_argument("--case", default="B", choices=["A", "B"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--base", default="implicit dashpots K=500 float32 coefficients", choices=sorted(VARIANTS))
    ap.add_argument("--at", type=float, default=7e-4, help="the snapshot's top displacement (d)")
    ap.add_argument("--steps", type=int, default=150, help="steps each setting continues (>= 100)")
    ap.add_argument("--settings", nargs="+", default=[""], help='space-separated key=value pairs; "": the base')
    ap.add_argument("--snapshots", default="/tmp/jaxcrush-oscillation-snapshots", help="where snapshots are kept")
    ap.add_argument("--wait", action="store_true", help="wait for another process to write the snapshot")
    ap.add_argument("--json", help="the log: one JSON line per setting, appended")
    ap.add_argument("--tables-from", nargs="+", help="print the tables from these logs instead of running")
    args = ap.parse_args()
    if args.tables_from:
        print(tables(read_rows(args.tables_from)))
        return
    if not args.json:
        raise SystemExit("--json LOG is needed (or --tables-from LOG)")
    if args.steps < 100:
        raise SystemExit(f"--steps must be >= 100 (the oscillation is measured over the last 100), got {args.steps}")
    for setting in args.settings:
        scene_of(args, setting)  # a bad setting stops here, before any run
    machine = describe_machine().lstrip("# ")
    print(machine, flush=True)
    common = dict(cells=args.cells, scene=args.scene, case=args.case, seed=args.seed, base=args.base, at=args.at,
                  machine=machine)
    tess = jc.tessellate_cylinder(args.cells, seed=args.seed)
    if args.wait:
        # Another process makes the snapshot: wait for it rather than run it twice.
        while not snapshot_path(args).exists():
            time.sleep(10)
    saved, row = snapshot(args, tess)
    if row is not None:
        append_row(args.json, dict(common, **row))
    for setting in args.settings:
        row = continue_from(args, tess, saved, setting)
        append_row(args.json, dict(common, **row))
        m = measures(row["force"])
        print(f"{row['setting']}: oscillation {m['oscillation']:.1%}, growth {m['growth']:.2f}, period "
              f"{m['period']:.0f} steps, {row['s_per_step']:.2f} s per step", flush=True)


if __name__ == "__main__":
    main()
