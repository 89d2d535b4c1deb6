"""Cost of the derivatives of Fmax against one forward run of the same objective.

    python benchmarks/gradients.py [--cells 500 2000] [--repeat 2] [--derivative implicit] [--json out.jsonl]

The smoothed diametral scene of ``tests/test_gradients.py`` (case A, damage ramp, compliant
contacts kappa = 100, projected Jacobi with 30 iterations), the records to the first force
drop (found by a plain run, not timed). Each program is compiled apart (compile time
reported) and run ``--repeat`` times (median):

* ``value``: the objective alone, one forward run: the baseline;
* ``forward3``: forward mode, 3 scalars (sigma_t, k_n, mu_walls), the tangents vmapped;
* ``reverse-map``: reverse mode, per-bond maps of sigma_n and sigma_t (and every scalar),
  records and steps checkpointed.

Memory: XLA's buffer assignment of each compiled program (``memory_analysis``: temporaries +
arguments + outputs, the peak the program can reach), and, for reverse mode, the same at a
quarter of the records and without checkpointing, to show how it grows.

``--derivative implicit``: the same with ``Solver(derivative="implicit")`` (the contact
solves' solutions differentiated instead of their iterations; not exact for Jacobi 30).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import jax

from _machine import describe_machine


def program_bytes(compiled) -> int:
    m = compiled.memory_analysis()
    return int(m.temp_size_in_bytes + m.argument_size_in_bytes + m.output_size_in_bytes)


def measure(fn, args, repeat):
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return {"compile_s": compile_s, "run_s": statistics.median(runs), "bytes": program_bytes(compiled)}


def run(n_cells, repeat, derivative="unrolled"):
    import jaxcrush as jc
    from jaxcrush.run.gradients import forward_program, reverse_program

    solver = jc.Solver(method="jacobi", max_iter=30, derivative=derivative)
    smooth = dict(bond_breakage="smooth", contact_stiffness=100.0, bond_damping="explicit", solver=solver)
    member = jc.Member(jc.tessellate_cylinder(n_cells, seed=0), jc.Scene.diametral("A", **smooth))
    t0 = time.perf_counter()
    objective = jc.FmaxObjective([member])
    plain_s = time.perf_counter() - t0
    fixed = dict(n_records=objective.n_records, dt=objective.dt)
    per_bond = ("sigma_n", "sigma_t")
    rev = jc.FmaxObjective([member], per_bond=per_bond, remat=True, **fixed)
    row = {"n": n_cells, "derivative": derivative, "n_records": objective.n_records, "record_every": objective.record_every,
           "steps": objective.n_records * objective.record_every, "plain_run_s": plain_s}
    programs = {"value": (objective, objective.params),
                "forward3": (forward_program(objective, ("sigma_t", "k_n", "mu_walls")), objective.params),
                "reverse_map": (reverse_program(rev), rev.params)}
    for name, (fn, params) in programs.items():
        row[name] = measure(fn, (params,), repeat)
        # Progress: a large N runs for hours; each measurement is kept as it comes.
        print(f"N = {n_cells} {derivative} {name}: {row[name]}", flush=True)
    # Memory only (compiled, not run): a quarter of the records, and no checkpointing.
    quarter = jc.FmaxObjective([member], per_bond=per_bond, remat=True, n_records=max(1, objective.n_records // 4),
                               dt=objective.dt)
    plain_ad = jc.FmaxObjective([member], per_bond=per_bond, remat=False, **fixed)
    row["reverse_quarter_bytes"] = program_bytes(jax.jit(reverse_program(quarter)).lower(quarter.params).compile())
    row["reverse_no_remat_bytes"] = program_bytes(jax.jit(reverse_program(plain_ad)).lower(plain_ad.params).compile())
    return row


def table(rows):
    out = ["| N | solver derivative | records x steps | value s | forward3 s (x value) | reverse map s (x value) | compile s (value / fwd / rev) "
           "| memory MB: value / forward3 / reverse map | reverse MB at T/4 | reverse MB unchecked |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        v, f, b = r["value"], r["forward3"], r["reverse_map"]
        mb = 1 / 2**20
        out.append(f"| {r['n']} | {r.get('derivative', 'unrolled')} | {r['n_records']} x {r['record_every']} | {v['run_s']:.1f} | {f['run_s']:.1f} "
                   f"({f['run_s'] / v['run_s']:.2f}x) | {b['run_s']:.1f} ({b['run_s'] / v['run_s']:.2f}x) | "
                   f"{v['compile_s']:.0f} / {f['compile_s']:.0f} / {b['compile_s']:.0f} | {v['bytes'] * mb:.0f} / "
                   f"{f['bytes'] * mb:.0f} / {b['bytes'] * mb:.0f} | {r['reverse_quarter_bytes'] * mb:.0f} | "
                   f"{r['reverse_no_remat_bytes'] * mb:.0f} |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, nargs="+", default=[500, 2000])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--derivative", choices=("unrolled", "implicit"), default="unrolled")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    print(describe_machine(), flush=True)
    rows = []
    for n in args.cells:
        row = run(n, args.repeat, args.derivative)
        rows.append(row)
        print(json.dumps(row), flush=True)
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(row) + "\n")
    print(table(rows))


if __name__ == "__main__":
    main()
