"""One time step from snapshots of a run, solved by each solver setting, against a very long
solve of the same step.

    python benchmarks/snapshot_solve.py --cells 500 --scene alpha60 --case B --seeds 0 1 \
        --bond-damping explicit implicit --at 4e-4 8e-4 \
        --settings "apgd 100" "apgd 500" "apgd 1000" "jacobi 1000" "apgd 500 cold" --json LOG

A whole run of a frictional scene is chaotic (round-off moves its Fmax by percents), so
solvers are ranked here on single steps: the run (the scene's default solver) is stopped when
the loading wall has travelled ``--at`` d, and the next step is posed from that state
(``dynamics.step.pose``: the bonds, the free velocities, the warm start) and solved by every
setting and by the reference (APGD with ``--reference-iterations``, warm-started). Per
setting, against the reference solution of the same posed problem:

* ``wall``: relative error of the loading wall's normal impulse (the force the run records);
* ``walls``: the largest relative error of any wall's impulse vector;
* ``velocity``: relative L2 error of the end-of-step velocities (v, omega) of the cells;
* ``faces``: relative L2 error of the cell-cell impulses (the redundant network's self-stress
  is not unique, so this one need not vanish for a converged solve);
* ``ms``: median wall time of the solve (compiled apart), and the solver's own residual.

``--contact-stiffness rigid 1e3 ...`` repeats all of it for rigid face contacts and for
compliant ones (``Scene.contact_stiffness``: kappa times the bond's normal stiffness), each
from its own run.

Each (seed, damping, stiffness, at) snapshot logs one JSON line per setting to ``--json``;
``--tables-from LOG`` prints the mean and the largest error per setting over the snapshots.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp

import jaxcrush as jc
from jaxcrush.dynamics.solver import solve_contacts
from jaxcrush.model import stability
from jaxcrush.model.prepare import host_model
from jaxcrush.dynamics.step import pose

from _log import append_row, read_rows
from _machine import describe_machine
from error_vs_runtime import SCENES, make_scene


def parse_setting(text: str) -> jc.Solver:
    """``"METHOD K [cold] [global] [closing] [relaxation=R]"``, e.g. ``"apgd 500"``, ``"jacobi 1000 cold"``,
    ``"apgd 3000 global"`` (``Solver.restart``), ``"apgd 100 closing"`` (``Solver.wall_multiplicity``),
    ``"apgd 1000 relaxation=1.9"``."""
    words = text.split()
    flags = [w for w in words[2:] if not w.startswith("relaxation=")]
    relax = [w.partition("=")[2] for w in words[2:] if w.startswith("relaxation=")]
    if len(words) < 2 or not set(flags) <= {"cold", "global", "closing"} or len(set(flags)) < len(flags) or len(relax) > 1:
        raise SystemExit(f"setting {text!r}: expected 'METHOD ITERATIONS [cold] [global] [closing] [relaxation=R]'")
    extra = {"restart": "global"} if "global" in flags else {}
    if "closing" in flags:
        extra["wall_multiplicity"] = "closing"
    if relax:
        extra["relaxation"] = float(relax[0])
    return jc.Solver(method=words[0], max_iter=int(words[1]), warm_start="cold" not in flags, **extra)


def snapshot(tess, scene, at):
    """``(model, params, state)`` of the run of ``scene`` when the loading wall has travelled
    ``at`` d (the state before the next step)."""
    res = jc.simulate(tess, scene, max_displacement=at, stop_after_peak=None, progress=False)
    model, params, _ = jc.init(tess, scene, dt=res.dt)
    state = jax.tree_util.tree_map(jnp.asarray, res.state)
    return model, params, state, res


def solver_of(scene, model, params, state, solver):
    """A compiled ``() -> (impulses, v6, iterations, residual)`` solving the posed step with
    ``solver`` (the model's Jacobi step rescaled to its relaxation)."""
    s = scene.replace(solver=solver)
    m = model.replace(jacobi_step=model.jacobi_step * (solver.relaxation / scene.solver.relaxation))

    @jax.jit
    def run(state):
        p = pose(s, m, params, state)
        imp, v, w, iters, res = solve_contacts(m, p.contacts, params, s, p.v_free, p.w_free, p.inv_inertia,
                                               p.start, m.dt)
        return imp, jnp.concatenate([v, w], axis=1), iters, res

    return lambda: run(state)


def timed(fn, repeat=3):
    out = jax.block_until_ready(fn())  # compile
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return out, 1e3 * statistics.median(times)


def errors(out, ref, wall_normal, loading) -> dict:
    (imp, v6, _, res), (imp_r, v6_r, _, _) = out, ref
    pw, pw_r = np.asarray(imp[1]), np.asarray(imp_r[1])  # [m, w]: component 0 is the normal
    index = np.asarray(wall_normal)
    per_wall = lambda p: np.array([p[:, index == i].sum(axis=1) for i in range(index.max() + 1)])  # noqa: E731
    w, w_r = per_wall(pw), per_wall(pw_r)  # [walls, m]
    rel = lambda a, b: float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))  # noqa: E731
    return dict(wall=float(w[loading, 0] / w_r[loading, 0] - 1),
                walls=max(rel(w[i], w_r[i]) for i in range(len(w))),
                velocity=rel(np.asarray(v6), np.asarray(v6_r)),
                faces=rel(np.asarray(imp[0]), np.asarray(imp_r[0])), residual=float(res))


def step_consistency(model, scene) -> dict:
    """How the solver's step relates to the frictional problem: ``lambda_max(D^-1 W)`` with D each
    contact row's own diagonal (what sets the step, ``stability.jacobi_lambda_max`` without the
    dashpot rows) and with the point's normal diagonal on all its rows (the D the step is used
    with); their ratio is the consistent relaxation. Also the median tangential-to-normal
    diagonal of the face points."""
    rows, mult = stability._contact_rows(model, scene.cell_friction, scene.wall_friction)
    h = rows @ stability._mass_factor(model).T
    diag = np.asarray(h.multiply(h).sum(axis=1)).ravel() * mult
    nf, nw = int(np.sum(model.face_mask)), int(np.sum(model.wall_mask))
    m_f, m_w = (3 if scene.cell_friction else 1), (3 if scene.wall_friction else 1)
    normal = np.concatenate([np.tile(diag[:nf], m_f), np.tile(diag[m_f * nf:m_f * nf + nw], m_w)])

    def lam(d):
        hs = sp.diags(1.0 / np.sqrt(d)) @ h
        return stability._largest_eigenvalue(lambda x: hs @ (hs.T @ x), hs.shape[0])

    per_row, per_point = stability.jacobi_lambda_max(model, scene.cell_friction, scene.wall_friction), lam(normal)
    ratio = float(np.median(diag[nf:m_f * nf] / np.tile(diag[:nf], m_f - 1))) if m_f > 1 else 1.0
    return dict(lambda_row=per_row, lambda_point=per_point, consistent_relaxation=per_row / per_point,
                tangential_over_normal=ratio)


def run_snapshots(args):
    machine = describe_machine().lstrip("# ")
    print(machine, flush=True)
    settings = {name: parse_setting(name) for name in args.settings}
    for seed in args.seeds:
        tess = jc.tessellate_cylinder(args.cells, seed=seed)
        for damping, kappa in itertools.product(args.bond_damping, args.contact_stiffness):
            scene = make_scene(SCENES[args.scene], args.case, bond_damping=damping,
                               contact_stiffness=None if kappa == "rigid" else float(kappa))
            loading = scene.wall_names.index(next(w.name for w in scene.walls if w.moving))
            host, _, _ = host_model(tess, scene)
            step = step_consistency(host, scene)
            print(f"seed {seed}: lambda_max(D^-1 W) {step['lambda_row']:.3g} with each row's diagonal (the step), "
                  f"{step['lambda_point']:.3g} with the points' normal one (consistent relaxation "
                  f"{step['consistent_relaxation']:.2f}); median tangential / normal diagonal "
                  f"{step['tangential_over_normal']:.2f}", flush=True)
            for at in args.at:
                model, params, state, res = snapshot(tess, scene, at)
                ref_solver = jc.Solver(max_iter=args.reference_iterations)
                ref, ref_ms = timed(solver_of(scene, model, params, state, ref_solver), repeat=1)
                head = dict(cells=args.cells, scene=args.scene, case=args.case, seed=seed, damping=damping,
                            contacts=kappa, at=at,
                            step=int(res.steps), dt=res.dt, machine=machine,
                            reference=f"apgd {args.reference_iterations}", reference_ms=ref_ms, **step)
                print(f"seed {seed} {damping} {kappa} contacts at {at:g} d (step {res.steps}, dt {res.dt:.3g}): "
                      f"reference {ref_ms:.0f} ms", flush=True)
                for name, solver in settings.items():
                    out, ms = timed(solver_of(scene, model, params, state, solver))
                    row = dict(head, setting=name, ms=ms, **errors(out, ref, model.wall_index, loading))
                    append_row(args.json, row)
                    print(f"  {name:>20}: wall {100 * row['wall']:+.3f} %  walls {100 * row['walls']:.3f} %  "
                          f"velocity {100 * row['velocity']:.3f} %  faces {100 * row['faces']:.1f} %  "
                          f"{ms:.1f} ms", flush=True)


def tables(rows) -> str:
    lines = []
    def key_of(r):
        return r["cells"], r["scene"], r["case"], r["damping"], r.get("contacts", "rigid")

    for key in sorted({key_of(r) for r in rows}):
        mine = [r for r in rows if key_of(r) == key]
        snaps = sorted({(r["seed"], r["at"]) for r in mine})
        dts = sorted({r["dt"] for r in mine})
        contacts = "rigid contacts" if key[4] == "rigid" else f"compliant contacts kappa = {key[4]}"
        lines += [f"N = {key[0]}, {key[1]}, case {key[2]}, {key[3]} dashpots, {contacts} "
                  f"(dt {dts[0]:.3g}-{dts[-1]:.3g}); "
                  f"{len(snaps)} snapshots (seed, top displacement): {snaps}; reference {mine[0]['reference']}", "",
                  "| setting | loading wall, mean abs | largest | any wall, largest | velocity, mean | largest "
                  "| cell-cell impulses, mean | ms per solve |", "|---|---|---|---|---|---|---|---|"]
        for name in dict.fromkeys(r["setting"] for r in mine):
            rs = [r for r in mine if r["setting"] == name]
            wall = [abs(r["wall"]) for r in rs]
            vel = [r["velocity"] for r in rs]
            lines.append(f"| {name} | {100 * np.mean(wall):.3f} % | {100 * max(wall):.3f} % | "
                         f"{100 * max(r['walls'] for r in rs):.3f} % | {100 * np.mean(vel):.3f} % | {100 * max(vel):.3f} % | "
                         f"{100 * np.mean([r['faces'] for r in rs]):.1f} % | {np.median([r['ms'] for r in rs]):.0f} |")
        lines.append("")
    return "\n".join(lines + ["Machines: " + "; ".join(sorted({r["machine"] for r in rows}))])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, default=500)
    ap.add_argument("--scene", default="alpha60", choices=list(SCENES))
    ap.add_argument("--case", default="B", choices=["A", "B"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--bond-damping", nargs="+", default=["explicit", "implicit"], choices=["explicit", "implicit"])
    ap.add_argument("--contact-stiffness", nargs="+", default=["rigid"],
                    help="'rigid' or kappa (Scene.contact_stiffness) for each set of snapshots")
    ap.add_argument("--at", type=float, nargs="+", default=[4e-4, 8e-4],
                    help="top displacements (d) at which the snapshots are taken")
    ap.add_argument("--settings", nargs="+", default=["apgd 100", "apgd 200", "apgd 500", "apgd 1000", "apgd 2000"])
    ap.add_argument("--reference-iterations", type=int, default=20000)
    ap.add_argument("--json", help="the log, one JSON line per setting and snapshot (appended)")
    ap.add_argument("--tables-from", nargs="+")
    args = ap.parse_args()
    if args.tables_from:
        print(tables(read_rows(args.tables_from)))
    elif not args.json:
        raise SystemExit("--json LOG is needed to run (or --tables-from LOG to tabulate)")
    else:
        run_snapshots(args)


if __name__ == "__main__":
    main()
