"""The diametral test at several sizes, cases and precisions: results and cost.

    python benchmarks/diametral.py [--sizes 500 1000 2000] [--cases A B] [--dtypes float64 float32]
                                   [--kernels auto] [--json out.jsonl]

For each run: Fmax, delta_crit, steps, wall time (compile apart), mean solver iterations, and
the cost split measured on the same model: one step with the scene's iteration cap against
one step with a single iteration gives the cost of a solver iteration and of the rest of the
step (bonds, contact geometry, bookkeeping), and the cost per contact point and iteration.
``--kernels xla native`` runs each scene with each ``Solver.kernel`` in turn (one process).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxcrush as jc
from jaxcrush.dynamics.scan import run_records
from jaxcrush.model.prepare import prepare
from jaxcrush.dynamics.state import initial_state

from _machine import describe_machine


def step_cost(tess, scene, iterations: int, repeats: int = 3) -> float:
    """Median seconds per step of ``scene`` with ``iterations`` solver iterations."""
    scene = scene.replace(solver=dataclasses.replace(scene.solver, max_iter=iterations, tol=0.0))
    model, params, _ = prepare(tess, scene)
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.dtype(scene.dtype)), params)
    state = initial_state(model, scene)
    run = run_records.lower(scene, model, params, state, 2, 25).compile()
    state, _ = run(model, params, state)
    jax.block_until_ready(state)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, _ = run(model, params, state)
        jax.block_until_ready(state)
        times.append((time.perf_counter() - t0) / 50)
    return float(np.median(times))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 1000, 2000])
    ap.add_argument("--cases", nargs="+", default=["A", "B"])
    ap.add_argument("--dtypes", nargs="+", default=["float64", "float32"])
    ap.add_argument("--kernels", nargs="+", default=["auto"], help="Solver.kernel values, each a run")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="append one JSON line per run to this file")
    args = ap.parse_args()
    print(describe_machine())
    print("| N | case | dtype | kernel | Fmax | delta_crit | steps | run s | compile s | ms/step | iter/step "
          "| ms/iteration | rest ms/step | ns/point/iter |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        tess = jc.tessellate_cylinder(n, seed=args.seed)
        for case in args.cases:
            for dtype, kernel in ((d, k) for d in args.dtypes for k in args.kernels):
                scene = jc.Scene.diametral(case, dtype=dtype)
                scene = scene.replace(solver=dataclasses.replace(scene.solver, kernel=kernel))
                res = jc.simulate(tess, scene, max_displacement=6e-3, stop_after_peak=0.3, progress=False)
                k = scene.solver.max_iter
                full, one = step_cost(tess, scene, k), step_cost(tess, scene, 1)
                per_iter = (full - one) / (k - 1)
                model, _, _ = prepare(tess, scene)
                points = int(np.asarray(model.face_mask).sum() + np.asarray(model.wall_mask).sum())
                row = dict(
                    n=n, case=case, dtype=dtype, kernel=kernel, fmax=res.fmax, delta_crit=res.delta_crit, steps=res.steps,
                    run_s=res.wall_time, compile_s=res.compile_time, ms_per_step=1e3 * res.wall_time / res.steps,
                    iterations=float(np.mean(res.solver_iterations)), ms_per_iteration=1e3 * per_iter,
                    rest_ms_per_step=1e3 * (one - per_iter), ns_per_point_iteration=1e9 * per_iter / points,
                    contact_points=points, bonds=tess.n_faces, status=res.status,
                )
                print(f"| {n} | {case} | {dtype} | {kernel} | {res.fmax:.4e} | {res.delta_crit:.3e} | {res.steps} | "
                      f"{res.wall_time:.0f} | {res.compile_time:.1f} | {row['ms_per_step']:.1f} | "
                      f"{row['iterations']:.0f} | {row['ms_per_iteration']:.3f} | {row['rest_ms_per_step']:.2f} | "
                      f"{row['ns_per_point_iteration']:.1f} |", flush=True)
                if args.json:
                    with open(args.json, "a") as f:
                        f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
