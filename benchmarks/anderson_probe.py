"""Anderson acceleration of the projected Jacobi map on one posed step, against APGD: a probe.

    python benchmarks/anderson_probe.py --cells 500 --case A --at 8e-4 --seeds 0 \
        --iterations 25 50 100 200 500 1000 3000 --memory 5 20 --json LOG
    python benchmarks/anderson_probe.py --tables-from LOG

Issue 26's Krylov candidate in its cheapest form: Anderson acceleration (type II, the
least-squares form of Walker and Ni, as SCS uses it on its splitting) keeps the last ``m``
iterates of the projected Jacobi map J (``dynamics.solver._project_step``, APGD's step, the
scene's relaxation) and takes the combination of their images whose residuals J(x) - x are
smallest (residuals weighted by 1 / sqrt(rho), the rows' scaled norm; Tikhonov term 1e-10 of
the Gram matrix's mean diagonal), then projects it back onto the cones. On a linear map it is
GMRES; on the projected one it is a heuristic. Built here on the XLA program, not in the
package: the question is how many iterations it saves, not its cost.

The run (the case's default scene, implicit dashpots) is stopped when the loading wall has
travelled ``--at`` d, the next step is posed from its state, and APGD (the case's default
relaxation) and Anderson with each ``--memory`` solve it with each iteration count, warm
started like the run, against APGD with ``--reference-iterations`` (relaxation 1), with the
errors of ``snapshot_solve.py`` (loading wall, any wall, velocity L2, cell-cell impulses).
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

import jaxcrush as jc
from jaxcrush.dynamics import solver as solver_module
from jaxcrush.dynamics.step import pose

from _log import append_row, read_rows
from _machine import describe_machine
from error_vs_runtime import SCENES, make_scene
from snapshot_solve import errors, snapshot, solver_of, timed

REGULARISATION = 1e-10


def posed_problem(scene, model, params, state):
    """``(data, start)``: the solver's problem of the step posed from ``state`` and its masked
    warm start (``dynamics.solver.contact_problem``)."""
    p = pose(scene, model, params, state)
    return solver_module.contact_problem(model, p.contacts, params, scene, p.v_free, p.w_free, p.inv_inertia,
                                         p.start, model.dt)


def admissible(scene, data, impulses):
    """``impulses`` projected onto the face and wall cones (dashpot rows are free)."""
    rows = zip(impulses[:2], (scene.cell_friction, scene.wall_friction), (data["mu_cells"], data["mu_walls"]))
    out = tuple(jnp.stack(solver_module._cone(x[0], x[1], x[2], mu)) if frictional else jnp.maximum(x, 0.0)
                for x, frictional, mu in rows)
    return out + tuple(impulses[2:])


def anderson(scene, model, params, state, iterations, memory):
    """A compiled ``() -> (impulses, v6, iterations, residual)`` of Anderson(``memory``) on the
    projected Jacobi map of the posed step."""
    sc = scene.replace(solver=dataclasses.replace(scene.solver, kernel="xla"))

    @jax.jit
    def run(state):
        data, start = posed_problem(sc, model, params, state)
        x0, unravel = ravel_pytree(start)
        c = data["contacts"]
        rho = (jnp.broadcast_to(c.face_rho, start[0].shape), jnp.broadcast_to(c.wall_rho, start[1].shape))
        rho = ravel_pytree(rho + ((c.dashpots.rho,) if len(start) > 2 else ()))[0]
        weight = 1.0 / jnp.sqrt(jnp.where(rho > 0, rho, 1.0))

        def image(x):
            return ravel_pytree(solver_module._project_step(sc, data, unravel(x)))[0]

        g0 = image(x0)
        carry = {"x": g0, "g": g0, "f": (g0 - x0) * weight, "dF": jnp.zeros((memory, x0.size), x0.dtype),
                 "dG": jnp.zeros((memory, x0.size), x0.dtype), "k": 0}

        def body(_, st):
            gx = image(st["x"])
            f = (gx - st["x"]) * weight
            slot = st["k"] % memory
            dF, dG = st["dF"].at[slot].set(f - st["f"]), st["dG"].at[slot].set(gx - st["g"])
            valid = (jnp.arange(memory) < jnp.minimum(st["k"] + 1, memory)).astype(x0.dtype)
            gram = dF @ dF.T * valid[:, None] * valid[None, :]
            gram = gram + REGULARISATION * (jnp.trace(gram) / memory + 1e-300) * jnp.eye(memory) + jnp.diag(1.0 - valid)
            gamma = jnp.linalg.solve(gram, (dF @ f) * valid)
            x = ravel_pytree(admissible(sc, data, unravel(gx - gamma @ dG)))[0]
            return {"x": x, "g": gx, "f": f, "dF": dF, "dG": dG, "k": st["k"] + 1}

        st = jax.lax.fori_loop(0, iterations - 1, body, carry)
        impulses = unravel(image(st["x"]))
        return impulses, solver_module._velocities(data, impulses), iterations, jnp.linalg.norm(st["f"])

    return lambda: run(state)


def tables(rows) -> str:
    """Per method and iteration count, over the snapshots: the mean |loading wall| error, the
    largest, and the mean velocity error."""
    snapshots = sorted({(r["seed"], r["at"]) for r in rows})
    lines = [f"{len(snapshots)} snapshots (seed, d): {snapshots}", "",
             "| iterations | method | loading wall, mean abs | largest | velocity (L2), mean | ms per solve, median |",
             "|---|---|---|---|---|---|"]

    def method(row):  # "apgd 100 relaxation=1.3" -> ("apgd", "relaxation=1.3")
        words = row["setting"].split()
        return words[0], words[2]

    methods = sorted({method(r) for r in rows})
    for k in sorted({r["iterations"] for r in rows}):
        for m in methods:
            got = [r for r in rows if r["iterations"] == k and method(r) == m]
            if not got:
                continue
            wall = [abs(r["wall"]) for r in got]
            ms = sorted(r["ms"] for r in got)[len(got) // 2]
            lines.append(f"| {k} | {' '.join(m)} | {100 * sum(wall) / len(wall):.2f} % | {100 * max(wall):.2f} % | "
                         f"{100 * sum(r['velocity'] for r in got) / len(got):.1f} % | {ms:.0f} |")
    return "\n".join(lines)


def snapshot_arguments(ap):
    """The probes' common options: the snapshots, the reference, the log."""
    ap.add_argument("--cells", type=int, default=500)
    ap.add_argument("--scene", choices=sorted(SCENES), default="alpha60")
    ap.add_argument("--case", choices=("A", "B"), default="A")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--at", type=float, nargs="+", default=[8e-4], help="snapshots: top displacement in d")
    ap.add_argument("--reference-iterations", type=int, default=30000)
    ap.add_argument("--json", default=None)
    ap.add_argument("--tables-from", nargs="+", default=None, metavar="LOG", help="print the tables of these logs")


def posed_snapshots(args):
    """Per (seed, snapshot) of ``args`` (``snapshot_arguments``): a dict with the tessellation,
    the scene (the case's default, implicit dashpots), the loading wall's index, ``model,
    params, state`` before the posed step, the run's result ``res``, the reference solve
    ``ref``, and ``head``, the log row's common fields."""
    machine = describe_machine().lstrip("# ")
    print(machine, flush=True)
    for seed in args.seeds:
        tess = jc.tessellate_cylinder(args.cells, seed=seed)
        scene = make_scene(SCENES[args.scene], args.case, bond_damping="implicit", solver=jc.default_solver(args.case))
        loading = scene.wall_names.index(next(w.name for w in scene.walls if w.moving))
        for at in args.at:
            model, params, state, res = snapshot(tess, scene, at)
            ref, ref_ms = timed(solver_of(scene, model, params, state,
                                          jc.Solver(max_iter=args.reference_iterations, relaxation=1.0)), repeat=1)
            print(f"seed {seed} at {at:g} d (step {res.steps}): reference APGD {args.reference_iterations} "
                  f"{ref_ms:.0f} ms", flush=True)
            head = dict(cells=args.cells, scene=args.scene, case=args.case, seed=seed, at=at, step=int(res.steps),
                        machine=machine, reference=f"apgd {args.reference_iterations}")
            yield dict(tess=tess, scene=scene, loading=loading, model=model, params=params, state=state, res=res,
                       ref=ref, head=head)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    snapshot_arguments(ap)
    ap.add_argument("--iterations", type=int, nargs="+", default=[25, 50, 100, 200])
    ap.add_argument("--memory", type=int, nargs="+", default=[5])
    args = ap.parse_args()
    if args.tables_from:
        print(tables([r for path in args.tables_from for r in read_rows(path)]))
        return
    for snap in posed_snapshots(args):
        scene, model, params, state = snap["scene"], snap["model"], snap["params"], snap["state"]
        for k in args.iterations:
            settings = {f"apgd {k} relaxation={scene.solver.relaxation}":
                        solver_of(scene, model, params, state, dataclasses.replace(scene.solver, max_iter=k,
                                                                                   kernel="xla"))}
            settings.update({f"anderson {k} memory={m}": anderson(scene, model, params, state, k, m)
                             for m in args.memory})
            for name, fn in settings.items():
                out, ms = timed(fn, repeat=1)
                row = dict(snap["head"], iterations=k, setting=name, ms=ms,
                           **errors(out, snap["ref"], model.wall_index, snap["loading"]))
                if args.json:
                    append_row(args.json, row)
                print(f"  {name:>28}: wall {100 * row['wall']:+.3f} %  walls {100 * row['walls']:.3f} %  "
                      f"velocity {100 * row['velocity']:.2f} %  faces {100 * row['faces']:.1f} %  {ms:.0f} ms",
                      flush=True)


if __name__ == "__main__":
    main()
