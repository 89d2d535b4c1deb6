"""Micro-benchmarks of the XLA:CPU patterns behind the solver loop's cost (benchmarks/RESULTS.md,
"Cost of a solver iteration").

    python benchmarks/xla_cpu_patterns.py [--cells 500] [--iterations 200]

Each pattern runs ``--iterations`` times inside one ``fori_loop`` (as the solver's iterations
do), float64, medians of 5:

* the reduction of the solver's per-face rows onto the cells (the grain of ``--cells`` cells,
  three-contact scene): ``.at[].add`` row- and component-major, ``segment_sum`` unsorted and
  sorted, a padded CSR gather + sum, sorted cumulative sums (microseconds per reduction, each
  checked against ``np.add.at``);
* ``a / sqrt(b)`` (which XLA rewrites to ``a * rsqrt(b)``) against the same with the divisor a
  select, and ``sqrt`` and a division alone (ns per element);
* three outputs sharing one square root, stacked into one array against kept apart, against
  one output using it (ns per element);
* ``--batch`` members sharing one grain's rows in a gather - update - scatter round: one
  member, the members vmapped (member axis leading) and the member axis innermost (ns per
  member and row).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxcrush as jc
from jaxcrush.model.prepare import prepare

from _machine import describe_machine


def looped(f, x, iterations):
    """Median seconds per application of ``f`` (``x -> x``-shaped) inside a ``fori_loop``."""
    g = jax.jit(lambda x: jax.lax.fori_loop(0, iterations, lambda i, x: f(x), x))
    jax.block_until_ready(g(x))
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(g(x))
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) / iterations


def reductions(cells, iterations):
    tess = jc.tessellate_cylinder(cells, seed=0)
    model, _, _ = prepare(tess, jc.Scene.three_contacts(np.deg2rad(60), "B"))
    p, q = np.asarray(model.bond_cells[:, 0]), np.asarray(model.bond_cells[:, 1])
    index = np.concatenate([q, p, np.asarray(model.wall_cell)])
    n, rows = model.mass.shape[0], index.size
    order = np.argsort(index, kind="stable")
    degree = np.bincount(index, minlength=n)
    starts = np.concatenate([[0], np.cumsum(degree)[:-1]])
    table = np.full((n, degree.max()), rows)
    for c in range(n):
        table[c, :degree[c]] = order[starts[c]:starts[c] + degree[c]]
    values = jnp.asarray(np.random.default_rng(0).random((rows, 6)))
    want = np.zeros((n, 6))
    np.add.at(want, index, np.asarray(values))
    idx, sidx, perm, tab = map(jnp.asarray, (index, index[order], order, table))
    bounds = np.concatenate([starts, [rows]])
    variants = {
        "at[].add, rows": lambda v: jnp.zeros((n, 6)).at[idx].add(v),
        "at[].add, component-major": lambda v: jnp.zeros((6, n)).at[:, idx].add(v.T).T,
        "segment_sum, unsorted": lambda v: jax.ops.segment_sum(v, idx, n),
        "segment_sum, sorted (permuted first)": lambda v: jax.ops.segment_sum(v[perm], sidx, n, indices_are_sorted=True),
        "padded CSR gather + sum": lambda v: jnp.sum(jnp.concatenate([v, jnp.zeros((1, 6))])[tab], axis=1),
        "sorted cumulative sums": lambda v: jnp.diff(jnp.concatenate([jnp.zeros((1, 6)), jnp.cumsum(v[perm], 0)])[bounds], axis=0),
    }
    print(f"\nReduction of {rows} rows of 6 onto {n} cells (max {degree.max()} rows per cell)\n")
    print("| variant | us per reduction | largest error |\n|---|---|---|")
    for name, reduce in variants.items():
        error = float(jnp.max(jnp.abs(reduce(values) - want)))
        # Fed back into the loop so that XLA keeps every iteration.
        seconds = looped(lambda v: v * (1.0 + 1e-12 * reduce(v)[0, 0]), values, iterations)
        print(f"| {name} | {1e6 * seconds:.1f} | {error:.0e} |")


def elementwise(iterations):
    b = 12660
    x = jnp.asarray(np.random.default_rng(1).random(b)) + 1.0
    x3 = jnp.asarray(np.random.default_rng(2).random((3, b))) + 1.0
    one = {
        "sqrt(x)": lambda x: jnp.sqrt(x) + 0.5,
        "1 / x": lambda x: 1.0 / x + 0.5,
        "x / sqrt(x + 1) (rewritten to x * rsqrt(x + 1))": lambda x: x / jnp.sqrt(x + 1.0) + 0.5,
        "x / where(x > 0, sqrt(x + 1), 1)": lambda x: x / jnp.where(x > 0, jnp.sqrt(x + 1.0), 1.0) + 0.5,
    }
    print("\nElementwise, ns per element\n\n| expression | ns |\n|---|---|")
    for name, f in one.items():
        print(f"| {name} | {1e9 * looped(f, x, iterations) / b:.2f} |")

    def root(x):
        return jnp.sqrt(x[0] * x[0] + x[1] * x[1] + x[2])

    shared = {
        "3 outputs stacked, all use the root": (lambda x: jnp.stack([c * 0.999 + 0.001 * root(x) for c in x]), x3),
        "3 outputs stacked, one uses the root": (
            lambda x: jnp.stack([x[0] * 0.999 + 0.001 * root(x), x[1] * 0.999, x[2] * 0.999]), x3),
        "3 outputs apart, all use the root": (
            lambda x: tuple(c * 0.999 + 0.001 * root(x) for c in x), tuple(x3)),
    }
    print("\nOne square root shared by three outputs, ns per point\n\n| layout | ns |\n|---|---|")
    for name, (f, start) in shared.items():
        print(f"| {name} | {1e9 * looped(f, start, iterations) / b:.2f} |")


def member_layouts(cells, iterations, batch):
    """One gather - update - scatter round of ``batch`` members sharing the grain's rows
    (the cell pairs of every face point and wall point, the rows' weights): vmapped (the
    member axis leading, as ``jax.vmap`` lays it out) against written with the member axis
    innermost (``[n, 6, B]``: each row's index and weights read once for all members)."""
    tess = jc.tessellate_cylinder(cells, seed=0)
    model, _, _ = prepare(tess, jc.Scene.three_contacts(np.deg2rad(60), "B"))
    p, q = np.asarray(model.bond_cells[:, 0]), np.asarray(model.bond_cells[:, 1])
    points = int(np.asarray(model.face_mask).shape[1])
    index = jnp.asarray(np.concatenate([np.repeat(p, points), np.repeat(q, points), np.asarray(model.wall_cell)]))
    n, rows = model.mass.shape[0], index.size
    rng = np.random.default_rng(3)
    weight = jnp.asarray(rng.random((rows, 6)) - 0.5)
    x = jnp.asarray(rng.random((batch, n, 6)))

    def single(v):  # [n, 6]
        u = jnp.sum(v[index] * weight, axis=1)  # each row's relative speed, [rows]
        return v + 1e-3 * jnp.zeros((n, 6)).at[index].add(jnp.tanh(u)[:, None] * weight)

    def minor(v):  # [n, 6, B]
        u = jnp.sum(v[index] * weight[:, :, None], axis=1)  # [rows, B]
        return v + 1e-3 * jnp.zeros(v.shape).at[index].add(jnp.tanh(u)[:, None, :] * weight[:, :, None])

    want = jax.vmap(single)(x)
    error = float(jnp.max(jnp.abs(jnp.moveaxis(minor(jnp.moveaxis(x, 0, -1)), -1, 0) - want)))
    one = looped(single, x[0], iterations)
    major = looped(jax.vmap(single), x, iterations)
    inner = looped(minor, jnp.moveaxis(x, 0, -1), iterations)
    print(f"\nMembers sharing one grain: a gather - update - scatter round over {rows} rows, {batch} members"
          f" (largest difference {error:.0e})\n")
    print("| layout | ns per member and row |\n|---|---|")
    for name, seconds, members in (("one member", one, 1), ("vmapped (member axis leading)", major, batch),
                                   ("member axis innermost", inner, batch)):
        print(f"| {name} | {1e9 * seconds / (rows * members):.2f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cells", type=int, default=500)
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--batch", type=int, default=8, help="members of the layout comparison")
    args = ap.parse_args()
    print(describe_machine())
    member_layouts(args.cells, args.iterations, args.batch)
    reductions(args.cells, args.iterations)
    elementwise(5 * args.iterations)


if __name__ == "__main__":
    main()
