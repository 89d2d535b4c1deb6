"""The cost of one contact-solver iteration: ns per contact point and iteration, what the
compiled loop does per iteration, and the share of a step outside the solve.

    python benchmarks/solver_cost.py [--sizes 500 2000 5000] [--cases A B]
                                     [--dtypes float64 float32] [--methods apgd jacobi]
                                     [--kernels xla native] [--coefficients float64 float32]
                                     [--iterations 100] [--profile] [--rest] [--json out.jsonl] [--batch 2 8]

For each size, case, dtype, method and kernel (``Solver.kernel``: the XLA program or the fused
C++ kernel, each row measured in the same process) and precision of the rows' coefficients
(``Solver.coefficients``): the three-contact scene (alpha = 60 deg, the case's
default damping and solver) is loaded for 50 steps (50 iterations each) so that contacts are
closed, sticking and slipping; then one step at the scene's iteration count against one with
a single iteration, compiled apart, medians: the difference over the count less one is one
iteration, measured inside the step with only the step's public pieces, so that the same
command times an older tree of the code (``git worktree add /tmp/old REV;
PYTHONPATH=/tmp/old python benchmarks/solver_cost.py``). Where the tree has
``dynamics.step.pose``, the solve alone too (``K + 1`` against 1 iterations, medians of 5), on
the posed problem of the next step. From the optimised HLO of the step: the operations of the solver's loop body (fusions,
copies, scatters: one pass over memory each) and the bytes they write per iteration.
``--profile`` adds the five costliest operations of the body (XLA's own per-operation timings,
``jax.profiler``; the XLA program only: the kernel is one custom call); ``--rest`` the
one-iteration step's time by stage (``rest_stages``: the kernel's input blocks and call, the
solve's own set-up, and the named scopes of ``dynamics.step``: drift, bonds, free velocities,
contact geometry, dashpot rows, after the solve). For the kernel, the
largest difference of its impulses from the XLA program's (same coefficients) on the posed
problem, relative to the largest impulse; with float32 coefficients also the difference from the
same kernel's solve with float64 coefficients. The step at the
default count gives the s per step, and the one-iteration step less one iteration the share of
a step outside the solve.
``--batch B...`` instead times the posed solve of B members vmapped over one tessellation
against the single solve in the same process (``measure_batch``).
Pin the process to one core (``taskset -c 0``) for the per-core figures.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import glob
import itertools
import json
import re
import shutil
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxcrush as jc
from jaxcrush.dynamics.scan import run_records
from jaxcrush.dynamics.solver import solve_contacts
from jaxcrush.dynamics.state import initial_state

try:  # the posed problem of a step (since 2026-12-18); older trees are timed by whole steps only
    from jaxcrush.dynamics.step import pose
except ImportError:
    pose = None
from jaxcrush.model.prepare import prepare

from _machine import describe_machine

ALPHA_DEG = 60.0
LOAD_STEPS = 50
_SKIP = ("get-tuple-element", "parameter", "constant", "bitcast", "tuple")


def _median_seconds(f, args, repeats=5):
    jax.block_until_ready(f(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _bytes(shape_text):
    sizes = {"f64": 8, "f32": 4, "s32": 4, "s64": 8, "pred": 1, "u32": 4, "u8": 1}
    total = 0
    for dtype, dims in re.findall(r"(f64|f32|s32|s64|pred|u32|u8)\[([\d,]*)\]", shape_text):
        total += sizes[dtype] * int(np.prod([int(d) for d in dims.split(",") if d] or [1]))
    return total


def loop_body_ops(hlo_text):
    """``[(name, opcode, output bytes)]`` of the biggest innermost while-loop body (one with no
    loop inside: the solver's iterations) in optimised HLO."""
    bodies = set(re.findall(r"while\([^\n]*?body=%([\w.\-]+)", hlo_text))
    best = []
    for body in bodies:
        start = hlo_text.index("%" + body + " ")
        comp = hlo_text[start:hlo_text.index("\n}\n", start)]
        if " while(" in comp:
            continue
        ops = []
        for line in comp.split("\n")[1:]:
            m = re.match(r"\s*(?:ROOT )?%([\w.\-]+) = (.+?) ([a-z][\w\-]*)\(", line)
            if m and m.group(3) not in _SKIP:
                ops.append((m.group(1), m.group(3), _bytes(re.sub(r"\{[^}]*\}", "", m.group(2)))))
        if len(ops) > len(best):
            best = ops
    return best


def _event_ns(f, args, names, repeats):
    """``Counter {operation name: ns}`` of XLA's per-operation events (``jax.profiler``) over
    ``repeats`` calls of ``f(*args)``, for the operations in ``names``."""
    folder = tempfile.mkdtemp()
    try:
        with jax.profiler.trace(folder):
            for _ in range(repeats):
                jax.block_until_ready(f(*args))
        data = jax.profiler.ProfileData.from_file(glob.glob(f"{folder}/**/*.xplane.pb", recursive=True)[0])
        total = collections.Counter()
        for plane in data.planes:
            for line in plane.lines:
                for event in line.events:
                    if event.name in names:
                        total[event.name] += event.duration_ns
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return total


def _profile(f, args, ops, iterations, points):
    """The five costliest loop-body operations, ns per point and iteration each."""
    total = _event_ns(f, args, {name for name, _, _ in ops}, 3)
    return [(name, t / 3 / iterations / points) for name, t in total.most_common(5)]


# The stages of a step's rest, by the JAX operation each XLA operation came from (its op_name,
# the first key it holds): the energy form's bond forces where a tree forms them by
# jax.linearize and its transpose (before 2026-12-24's closed form), the kernel's call and its
# input blocks (the solver's kernel branch), then the named scopes of `dynamics.step` (trees
# since 2026-12-25; in older ones everything but the first three counts as "after the solve").
_STAGES = (("bond forces by jax.linearize (trees before the closed form)", "jvp("), ("kernel call", "ffi_call"),
           ("kernel input blocks", "cond/branch"), ("solve: rows, set-up and velocities", "/solve/"),
           ("drift", "/drift/"), ("bonds", "/bonds/"), ("free velocities", "/free_velocities/"),
           ("contact geometry", "/contact_geometry/"), ("dashpot rows", "/dashpot_rows/"),
           ("after the solve (drift, energies, records)", ""))


def _stage(op_name):
    return next(name for name, key in _STAGES if key in op_name)


def rest_stages(program, args, repeats=5):
    """``{stage: ms per call}`` of a compiled step from XLA's per-operation events
    (``jax.profiler``), grouped by ``_STAGES``."""
    hlo = program.as_text()
    origin = {m.group(1): m.group(2) for m in re.finditer(r"%([\w.\-]+) = [^\n]*?op_name=\"([^\"]+)\"", hlo)}
    total = collections.Counter()
    for name, ns in _event_ns(program, args, origin, repeats).items():
        total[_stage(origin[name])] += ns
    return {name: total[name] / repeats / 1e6 for name, _ in _STAGES}


def loaded(tess, case, dtype, method, kernel="xla", coefficients="float64"):
    """``(scene, model, params, state, points)``: the scene after its loading steps (with the
    XLA program), its solver set to ``kernel`` where the tree has ``Solver.kernel`` (and to
    ``coefficients`` where it has ``Solver.coefficients``)."""
    scene = jc.Scene.three_contacts(np.deg2rad(ALPHA_DEG), case, dtype=dtype)
    scene = scene.replace(solver=dataclasses.replace(scene.solver, method=method))
    use = {"kernel": kernel} if hasattr(scene.solver, "kernel") else {}
    if not use and kernel != "xla":
        raise SystemExit(f"kernel {kernel!r}: this tree has no Solver.kernel")
    if hasattr(scene.solver, "coefficients"):
        use["coefficients"] = coefficients
    elif coefficients != "float64":
        raise SystemExit(f"coefficients {coefficients!r}: this tree has no Solver.coefficients")
    model, params, _ = prepare(tess, scene)
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.dtype(dtype)), params)
    state = initial_state(model, scene)
    loading = scene.replace(solver=dataclasses.replace(scene.solver, max_iter=50))
    state, _ = run_records(loading, model, params, state, 1, LOAD_STEPS)
    scene = scene.replace(solver=dataclasses.replace(scene.solver, **use))
    points = int(np.asarray(model.face_mask).sum() + np.asarray(model.wall_mask).sum())
    return scene, model, params, state, points


def _with_iterations(scene, k):
    return scene.replace(solver=dataclasses.replace(scene.solver, max_iter=k, tol=0.0))


def _posed_solver(scene, model, params, k):
    """The solve alone with ``k`` iterations, a function of the posed problem's arrays."""
    sc = _with_iterations(scene, k)
    return lambda c, vf, wf, ii, st: solve_contacts(model, c, params, sc, vf, wf, ii, st, model.dt)


def measure(tess, case, dtype, method, kernel, coefficients, iterations, profile, rest=False, repeats=5):
    scene, model, params, state, points = loaded(tess, case, dtype, method, kernel, coefficients)

    def one_step(k):
        return run_records.lower(_with_iterations(scene, k), model, params, state, 1, 1).compile()

    def step_seconds(program, repeats=5):
        return _median_seconds(lambda s: program(model, params, s), (state,), repeats=repeats)

    # One step at the scene's iteration count against one with 1: the iteration within a
    # whole step. (Only the step's public pieces: this runs against older trees of the code.)
    k = scene.solver.max_iter
    long, one = one_step(k), one_step(1)
    step_s, one_s = step_seconds(long, repeats=3), step_seconds(one, repeats)
    per_step_iteration = (step_s - one_s) / (k - 1)
    ops = loop_body_ops(long.as_text()) if kernel == "xla" else []
    row = dict(n=tess.n_cells, case=case, dtype=dtype, method=method, kernel=kernel, coefficients=coefficients,
               contact_points=points,
               ms_per_iteration=1e3 * per_step_iteration, ns_per_point_iteration=1e9 * per_step_iteration / points,
               body_ops=len(ops), body_fusions=sum(op == "fusion" for _, op, _ in ops),
               body_copies=sum(op == "copy" for _, op, _ in ops),
               body_bytes_written=sum(b for _, _, b in ops))
    row["bytes_written_per_point"] = row["body_bytes_written"] / points
    if profile and ops:
        row["costliest"] = _profile(lambda s: long(model, params, s), (state,), ops, k, points)
    if rest:
        row["rest_ms"] = rest_stages(one, (model, params, state), repeats)
    if pose is not None:
        # The solve alone, on the posed problem of the next step.
        posed = jax.jit(pose, static_argnums=0)(scene, model, params, state)
        args = (posed.contacts, posed.v_free, posed.w_free, posed.inv_inertia, posed.start)
        solve_long = jax.jit(_posed_solver(scene, model, params, iterations + 1))
        solve_one = jax.jit(_posed_solver(scene, model, params, 1))
        per_iteration = (_median_seconds(solve_long, args) - _median_seconds(solve_one, args)) / iterations
        row["solve_ns_per_point_iteration"] = 1e9 * per_iteration / points
        got = solve_long(*args)[0]

        def difference(**change):
            other = scene.replace(solver=dataclasses.replace(scene.solver, **change))
            want = jax.jit(_posed_solver(other, model, params, iterations + 1))(*args)[0]
            scale = max(float(np.abs(np.asarray(w)).max()) for w in want)
            return max(float(np.abs(np.asarray(w) - np.asarray(g)).max()) for w, g in zip(want, got)) / scale

        if kernel != "xla":
            row["xla_difference"] = difference(kernel="xla")
        if coefficients != "float64":
            row["float64_difference"] = difference(coefficients="float64")
    # The rest of a step (bonds, contact geometry, bookkeeping): a one-iteration step less
    # one iteration.
    row["s_per_step"] = step_s
    row["one_iteration_step_s"] = one_s
    row["iterations_per_step"] = k
    row["outside_solve"] = max(one_s - per_step_iteration, 0.0) / step_s
    return row


def measure_batch(tess, case, dtype, method, kernel, coefficients, iterations, batch, profile):
    """The posed solve of ``batch`` members vmapped on one tessellation (an alpha or parameter
    sweep's shape: the model shared, each member's contact problem, velocities and warm start
    its own; here the same posed problem with its values scaled by 1 + 1e-3 m for member m,
    which the fixed-length loop's cost does not see) against the single solve, in one process:
    ns per member, point and iteration, and the batched loop body's operations and bytes
    written per member and point."""
    scene, model, params, state, points = loaded(tess, case, dtype, method, kernel, coefficients)
    posed = jax.jit(pose, static_argnums=0)(scene, model, params, state)
    single = (posed.contacts, posed.v_free, posed.w_free, posed.inv_inertia, posed.start)
    members = jax.tree_util.tree_map(lambda x: jnp.stack([x * (1 + 1e-3 * m) for m in range(batch)]), single)
    row = dict(n=tess.n_cells, case=case, dtype=dtype, method=method, kernel=kernel, coefficients=coefficients,
               contact_points=points, batch=batch)
    for label, args, wrap in (("single", single, lambda f: f), ("batch", members, jax.vmap)):
        long = jax.jit(wrap(_posed_solver(scene, model, params, iterations + 1)))
        one = jax.jit(wrap(_posed_solver(scene, model, params, 1)))
        per_iteration = (_median_seconds(long, args) - _median_seconds(one, args)) / iterations
        width = batch if label == "batch" else 1
        row[f"{label}_ns_per_member_point_iteration"] = 1e9 * per_iteration / (points * width)
        if label == "batch":
            compiled = long.lower(*args).compile()
            ops = loop_body_ops(compiled.as_text()) if kernel == "xla" else []
            row.update(body_ops=len(ops), body_copies=sum(op == "copy" for _, op, _ in ops),
                       bytes_written_per_member_point=sum(b for _, _, b in ops) / (points * batch))
            if profile and ops:
                row["costliest"] = _profile(compiled, args, ops, iterations + 1, points * batch)
    row["batch_over_single"] = row["batch_ns_per_member_point_iteration"] / row["single_ns_per_member_point_iteration"]
    return row


def _append(path, row):
    if path:
        with open(path, "a") as f:
            f.write(json.dumps(row) + "\n")


def _table(args, columns, measure_row, cells, extras=(None,)):
    """Print a table: a row per size, case, dtype, method, kernel, coefficients (and extra),
    ``measure_row(tess, case, dtype, method, kernel, coefficients, extra)`` giving the row and
    ``cells(row)`` its columns after the first seven."""
    head = ["N", "case", "dtype", "method", "kernel", "coefficients", "contact points"] + columns
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for n in args.sizes:
        tess = jc.tessellate_cylinder(n, seed=args.seed)
        for case, dtype, method, extra, kernel, coefficients in itertools.product(
                args.cases, args.dtypes, args.methods, extras, args.kernels, args.coefficients):
            row = measure_row(tess, case, dtype, method, kernel, coefficients, extra)
            print(f"| {n} | {case} | {dtype} | {method} | {kernel} | {coefficients} | {row['contact_points']} "
                  f"| {cells(row)} |", flush=True)
            if args.profile and "costliest" in row:
                print("    costliest: " + ", ".join(f"{name} {ns:.2f} ns" for name, ns in row["costliest"]))
            if "rest_ms" in row:
                print("    one-iteration step, ms: " + ", ".join(f"{name} {ms:.2f}" for name, ms in row["rest_ms"].items())
                      + f" (sum {sum(row['rest_ms'].values()):.2f})")
            _append(args.json, row)


def _step_cells(row):
    diff = f"{row['xla_difference']:.0e}" if "xla_difference" in row else ""
    if "float64_difference" in row:
        diff += f" (from float64 coefficients {row['float64_difference']:.0e})"
    return (f"{row['ms_per_iteration']:.3f} | {row['ns_per_point_iteration']:.1f} / "
            f"{row.get('solve_ns_per_point_iteration', float('nan')):.1f} | "
            f"{row['body_ops']} ({row['body_fusions']}, {row['body_copies']}) | "
            f"{row['bytes_written_per_point']:.0f} | {row['s_per_step']:.3f} "
            f"({row['iterations_per_step']}) | {100 * row['outside_solve']:.0f} % | {diff}")


def _batch_cells(row):
    return (f"{row['batch']} | {row['single_ns_per_member_point_iteration']:.1f} / "
            f"{row['batch_ns_per_member_point_iteration']:.1f} | {row['batch_over_single']:.2f} | "
            f"{row['body_ops']} ({row['body_copies']}) | {row['bytes_written_per_member_point']:.0f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 2000])
    ap.add_argument("--cases", nargs="+", default=["A", "B"])
    ap.add_argument("--dtypes", nargs="+", default=["float64", "float32"])
    ap.add_argument("--methods", nargs="+", default=["apgd"])
    ap.add_argument("--kernels", nargs="+", default=["xla", "native"], help="Solver.kernel values to time")
    ap.add_argument("--coefficients", nargs="+", default=["float64"], choices=("float64", "float32"),
                    help="Solver.coefficients values to time")
    ap.add_argument("--iterations", type=int, default=100, help="K: the posed solve runs K + 1 iterations")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=5,
                    help="calls of the one-iteration step (and of --rest's profile) whose median is taken")
    ap.add_argument("--profile", action="store_true", help="the five costliest loop-body operations")
    ap.add_argument("--rest", action="store_true",
                    help="the one-iteration step's time by stage (XLA's per-operation events, _STAGES)")
    ap.add_argument("--batch", type=int, nargs="+", default=None,
                    help="instead: the posed solve of this many vmapped members against the single solve")
    ap.add_argument("--json", default=None, help="append one JSON line per row to this file")
    args = ap.parse_args()
    print(describe_machine())
    if args.batch:
        if pose is None:
            raise SystemExit("--batch needs dynamics.step.pose (the tree times whole steps only)")
        _table(args, ["batch", "ns per member, point and iteration: single / batched", "batched over single",
                      "batched loop body: ops (copies)", "bytes written per member and point"],
               lambda t, c, d, m, k, f, b: measure_batch(t, c, d, m, k, f, args.iterations, b, args.profile),
               _batch_cells, extras=args.batch)
        return
    _table(args, ["ms per iteration", "ns per point and iteration (in a step / the solve alone)",
                  "loop-body ops (fusions, copies)", "bytes written per point and iteration",
                  "s per step (iterations)", "outside the solve", "difference from the XLA impulses"],
           lambda t, c, d, m, k, f, _: measure(t, c, d, m, k, f, args.iterations, args.profile, args.rest, args.repeats), _step_cells)


if __name__ == "__main__":
    main()
