"""Where a posed step's contact solve is slow: the wall points of a cell. A probe.

    python benchmarks/wall_modes_probe.py --cells 500 --scene alpha60 --case A --seeds 0 --at 8e-4 \
        --json LOG
    python benchmarks/wall_modes_probe.py --tables-from LOG

On the quadratic program of a posed case-A step with frictionless walls (frictionless cells and
walls: the dual problem is ``min 0.5 P.(W + C) P + q.P`` over ``P_n >= 0``, its velocities unique),
solved to ``--reference-iterations`` of APGD (relaxation 1) from the run's warm start:

* ``walls``: the cells' wall contacts: (cell, wall) pairs and their points, and for the pairs that
  carry load their compressed points, the points ``Solver(wall_multiplicity="closing")`` counts
  (``dynamics.solver.closing_wall_points``) and how far the nearest other point is, in wall
  steps of travel (``--only-walls``: this alone, minutes);
* ``unique``: the range of the loading wall's normal impulse over the solution set near the
  reference, by two linear programs (scipy's HiGHS): self-stresses ``s`` (``H s = 0``, H the rows'
  wrenches on the cells) on the rows in compression, ``P + s >= 0``, min and max of the loading
  wall's total. 0 means the force the run records is a property of the step, not of the solver's
  path.
* ``active``: the compressed points (``P_n > 1e-9 max P_n``) of the warm start and of the
  reference, and how many of the warm start's carry load they should not.
* ``cg``: conjugate gradients on the linear problem of the reference's compressed rows (the
  active set known), in the variables scaled by the rows' steps, with the steps of
  ``Solver(wall_multiplicity="all")`` and ``"closing"`` (``dynamics.solver._closing_wall_steps``):
  per iteration count the loading wall's error, the velocity error (both against the
  reference), and the extreme Ritz values of the Lanczos process (the scaled operator's
  spectrum as CG sees it). With ``"all"`` also the lowest Ritz vectors (Lanczos with full
  reorthogonalisation): the share of each in the wall rows and the number of cells it spans
  (participation ratio of its squared entries gathered per cell).

Built on the XLA program, not in the package.
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
from jax.flatten_util import ravel_pytree
from scipy.optimize import linprog

import jaxcrush as jc
from jaxcrush.dynamics import solver as solver_module

from _log import append_row, read_rows
from _machine import describe_machine
from anderson_probe import posed_problem
from error_vs_runtime import SCENES, make_scene
from snapshot_solve import errors, solver_of, timed
from twolevel_probe import dual_gradient

COUNTS = (25, 50, 100, 200, 400, 1000)
TINY = 1e-9  # compressed: P_n above this fraction of the largest


def _vector(t):
    return np.stack([np.asarray(x) for x in t], -1)


def uniqueness(model, data, ref, loading):
    """``(min, max)`` relative change of the loading wall's normal impulse over the self-stresses
    of the rows in compression (frictionless rows)."""
    c = data["contacts"]
    pf, pw = np.asarray(ref[0][0][0]), np.asarray(ref[0][1][0])
    n = model.mass.shape[0]
    p, q = np.asarray(model.bond_cells[:, 0]), np.asarray(model.bond_cells[:, 1])
    bi, ki = np.nonzero((pf > TINY * pf.max()) & np.asarray(data["face_active"]))
    normal, ang = _vector(c.face_frame[0])[bi], (_vector(c.face_ang[0][0])[bi, ki], _vector(c.face_ang[1][0])[bi, ki])
    wi = np.flatnonzero((pw > TINY * pw.max()) & np.asarray(data["wall_active"]))
    wcell = np.asarray(model.wall_cell)[wi]
    cols = [np.arange(len(bi)), len(bi) + np.arange(len(wi))]
    r, col, v = [], [], []
    for i in range(3):  # face rows on q (+) and p (-); wall rows on their cell
        for cell, sign, a in ((q[bi], 1.0, ang[1]), (p[bi], -1.0, ang[0])):
            r += [6 * cell + i, 6 * cell + 3 + i]
            col += [cols[0]] * 2
            v += [sign * normal[:, i], sign * a[:, i]]
        r += [6 * wcell + i, 6 * wcell + 3 + i]
        col += [cols[1]] * 2
        v += [_vector(c.wall_frame[0])[wi, i], _vector(c.wall_ang[0])[wi, i]]
    h = sp.csr_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(col))), shape=(6 * n, len(bi) + len(wi)))
    scale = np.concatenate([np.full(len(bi), pf.max()), np.full(len(wi), pw.max())])
    h = h @ sp.diags(scale)  # variables in units of the largest impulse of their kind
    h = h[np.asarray(abs(h).sum(axis=1)).ravel() > 0]
    h = sp.diags(1.0 / np.asarray(abs(h).max(axis=1).todense()).ravel()) @ h
    base = np.concatenate([pf[bi, ki], pw[wi]]) / scale
    on_loading = np.concatenate([np.zeros(len(bi)), (np.asarray(model.wall_index)[wi] == loading) * pw.max()])
    total = np.sum(pw[np.asarray(model.wall_index) == loading])
    bounds = [(-b, 100.0) for b in base]
    out = []
    for sense in (1.0, -1.0):
        res = linprog(sense * on_loading / total, A_eq=h, b_eq=np.zeros(h.shape[0]), bounds=bounds, method="highs")
        if res.status != 0:
            raise RuntimeError(f"linprog: {res.message}")
        out.append(sense * res.fun)
    return out


def wall_points(model, data, ref):
    """The cells' wall contacts: (cell, wall) pairs with points, points per pair, and over the
    pairs with a compressed point: compressed points per pair, closing points per pair (those
    ``Solver(wall_multiplicity="closing")`` counts), and the smallest gap of the pair's other
    points in units of the loading wall's travel in one step (theta dt times its speed)."""
    c = data["contacts"]
    cell, wall, mask = (np.asarray(x) for x in (model.wall_cell, model.wall_index, model.wall_mask))
    pair = np.unique(cell * 1000 + wall, return_inverse=True)[1].ravel()
    pw = np.asarray(ref[0][1][0])
    compressed = (pw > TINY * pw.max()) & mask
    step = float(data["theta_dt"]) * float(np.max(np.abs(np.asarray(c.wall_speed))))
    closing = np.asarray(solver_module.closing_wall_points(model, c, data["params"], data["v6_free"], data["theta_dt"]))
    gap = np.asarray(c.wall_gap)
    per_pair = np.bincount(pair, weights=mask)
    loaded = np.flatnonzero(np.bincount(pair, weights=compressed) > 0)
    rows = []
    for g in loaded:
        own = (pair == g) & mask
        others = own & ~compressed
        rows.append((int(own.sum()), int((own & compressed).sum()), int((own & closing).sum()),
                     float(gap[others].min() / step) if others.any() else np.inf))
    rows = np.array(rows)
    return dict(pairs=int(np.sum(per_pair > 0)), points_mean=float(per_pair[per_pair > 0].mean()),
                points_max=int(per_pair.max()), loaded_pairs=len(loaded),
                loaded_points_min=int(rows[:, 0].min()), loaded_points_max=int(rows[:, 0].max()),
                compressed_max=int(rows[:, 1].max()), closing_min=int(rows[:, 2].min()),
                closing_max=int(rows[:, 2].max()), next_gap_min=float(rows[:, 3].min()),
                next_gap_median=float(np.median(rows[:, 3])))


def cg_study(model, data, start, ref, loading, multiplicity, ritz_vectors=0):
    """Rows of CG on the reference's compressed rows with the steps of ``multiplicity``."""
    c = data["contacts"]
    if multiplicity == "closing":
        c = solver_module._closing_wall_steps(model, c, data["params"], data["scene"], data["v6_free"],
                                              data["inv_inertia"], data["theta_dt"])
    homogeneous = dict(data, v6_free=jnp.zeros_like(data["v6_free"]), face_bias=0.0 * data["face_bias"],
                       wall_bias=0.0 * data["wall_bias"], contacts=dataclasses.replace(c, wall_speed=0.0 * c.wall_speed))
    p_ref = ref[0]
    x_ref, unravel = ravel_pytree(p_ref)
    rows = [((p_ref[0][0] > TINY * p_ref[0].max()) & data["face_active"])[None],
            ((p_ref[1][0] > TINY * p_ref[1].max()) & data["wall_active"])[None]]
    rho = [jnp.broadcast_to(c.face_rho, p_ref[0].shape), jnp.broadcast_to(c.wall_rho, p_ref[1].shape)]
    if len(p_ref) > 2:
        rows.append(jnp.broadcast_to(c.dashpots.mask, p_ref[2].shape[1:])[None] & (c.dashpots.rho > 0))
        rho.append(c.dashpots.rho)
    free = ravel_pytree(tuple(jnp.broadcast_to(m, x.shape) * 1.0 for m, x in zip(rows, p_ref)))[0]
    s = jnp.sqrt(jnp.where(free > 0, ravel_pytree(tuple(rho))[0], 0.0))
    op = jax.jit(lambda y: s * ravel_pytree(dual_gradient(model, homogeneous, unravel(s * y)))[0])
    q = s * ravel_pytree(dual_gradient(model, data, unravel(jnp.zeros_like(x_ref))))[0]
    sizes = [int(np.prod(x.shape)) for x in p_ref]
    n_face, n_wall = sizes[0], sizes[1]

    def measure(y):
        p = unravel(s * y)
        return errors((p, solver_module._velocities(data, p), 0, 0.0), ref, model.wall_index, loading)

    y = jnp.where(free > 0, ravel_pytree(start)[0] / jnp.where(s > 0, s, 1.0), 0.0)
    r = -(op(y) + q)
    d, rr = r, r @ r
    alphas, betas, out = [], [], []
    for k in range(1, max(COUNTS) + 1):
        ad = op(d)
        a = rr / (d @ ad)
        y, r = y + a * d, r - a * ad
        rr_next = r @ r
        b = rr_next / rr
        d, rr = r + b * d, rr_next
        alphas.append(float(a))
        betas.append(float(b))
        if k in COUNTS:
            # The Lanczos tridiagonal of CG's coefficients: its eigenvalues are the Ritz values.
            diag = [1 / alphas[0]] + [1 / alphas[i] + betas[i - 1] / alphas[i - 1] for i in range(1, k)]
            off = [np.sqrt(betas[i]) / alphas[i] for i in range(k - 1)]
            ritz = np.linalg.eigvalsh(np.diag(diag) + np.diag(off, 1) + np.diag(off, -1))
            e = measure(y)
            out.append(dict(kind="cg", multiplicity=multiplicity, iterations=k, wall=e["wall"], velocity=e["velocity"],
                            ritz_min=float(ritz[0]), ritz_max=float(ritz[-1])))
    if ritz_vectors:
        out.append(dict(kind="ritz", multiplicity=multiplicity,
                        vectors=lowest_ritz(op, q, ritz_vectors, model, n_face, n_wall, p_ref)))
    return out


def lowest_ritz(op, q, count, model, n_face, n_wall, p_ref, steps=400):
    """The ``count`` lowest Ritz pairs of ``op`` after ``steps`` Lanczos steps from ``q``: per pair
    its value, the share of its squared entries in the wall rows and its participation (cells)."""
    basis, alphas, betas = [q / jnp.linalg.norm(q)], [], []
    last, b_last = jnp.zeros_like(q), 0.0
    for _ in range(steps):
        w = op(basis[-1]) - b_last * last
        a = basis[-1] @ w
        stack = jnp.stack(basis)
        w = w - a * basis[-1]
        w = w - stack.T @ (stack @ w)
        w = w - stack.T @ (stack @ w)
        b = jnp.linalg.norm(w)
        alphas.append(float(a))
        betas.append(float(b))
        last, b_last = basis[-1], b
        basis.append(w / b)
    values, u = np.linalg.eigh(np.diag(alphas) + np.diag(betas[:-1], 1) + np.diag(betas[:-1], -1))
    stack = np.asarray(jnp.stack(basis[:steps]))
    n_bonds, cells, wall_cell = p_ref[0].shape[1], np.asarray(model.bond_cells), np.asarray(model.wall_cell)
    out = []
    for j in range(count):
        x = stack.T @ u[:, j]
        e2 = (x / np.linalg.norm(x)) ** 2
        per_face = e2[:n_face].reshape(n_bonds, -1).sum(1) + e2[n_face + n_wall:].reshape(-1, n_bonds).sum(0)
        per_cell = np.zeros(model.mass.shape[0])
        for side in (0, 1):
            np.add.at(per_cell, cells[:, side], per_face / 2)
        np.add.at(per_cell, wall_cell, e2[n_face:n_face + n_wall].reshape(-1, wall_cell.size).sum(0))
        per_cell /= per_cell.sum()
        out.append(dict(value=float(values[j]), wall_share=float(e2[n_face:n_face + n_wall].sum()),
                        cells=float(1.0 / np.sum(per_cell**2))))
    return out


def tables(rows) -> str:
    snaps = sorted({(r["seed"], r["at"]) for r in rows})
    lines = [f"{len(snaps)} snapshots (seed, d): {snaps}", ""]
    for r in rows:
        if r["kind"] == "unique":
            lines.append(f"seed {r['seed']} at {r['at']:g} d: loading wall over the self-stresses: "
                         f"{r['low']:+.1e} .. {r['high']:+.1e}; compressed points: warm start {r['start_points']}, "
                         f"reference {r['ref_points']}, shared {r['shared']}, the warm start's extra carry "
                         f"{100 * r['extra_share']:.1f} % of its face impulse")
    for r in rows:
        if r["kind"] == "walls":
            lines.append(f"seed {r['seed']} at {r['at']:g} d: {r['pairs']} (cell, wall) pairs with points, "
                         f"{r['points_mean']:.1f} points per pair on average (largest {r['points_max']}); "
                         f"{r['loaded_pairs']} pairs carry load, with {r['loaded_points_min']}-{r['loaded_points_max']} "
                         f"points each, of which 1-{r['compressed_max']} compressed and {r['closing_min']}-"
                         f"{r['closing_max']} closing; the nearest other point {r['next_gap_min']:.1f} "
                         f"(median {r['next_gap_median']:.1f}) wall steps of travel away")
    cg = [r for r in rows if r["kind"] == "cg"]
    if cg:
        lines += ["", "| multiplicity | CG iterations | loading wall, mean abs | velocity, mean | Ritz min, median | "
                  "Ritz max |", "|---|---|---|---|---|---|"]
    for m in ("all", "closing"):
        for k in COUNTS:
            got = [r for r in cg if r["multiplicity"] == m and r["iterations"] == k]
            if got:
                lines.append(f"| {m} | {k} | {100 * np.mean([abs(r['wall']) for r in got]):.3f} % | "
                             f"{100 * np.mean([r['velocity'] for r in got]):.2f} % | "
                             f"{np.median([r['ritz_min'] for r in got]):.1e} | {np.median([r['ritz_max'] for r in got]):.2f} |")
    for r in rows:
        if r["kind"] == "ritz":
            lines.append(f"\nseed {r['seed']} at {r['at']:g} d, lowest Ritz vectors ({r['multiplicity']}): " + "; ".join(
                f"{v['value']:.1e}: {100 * v['wall_share']:.0f} % wall rows, {v['cells']:.0f} cells" for v in r["vectors"]))
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cells", type=int, default=500)
    ap.add_argument("--scene", choices=sorted(SCENES), default="alpha60")
    ap.add_argument("--case", choices=("A",), default="A")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--at", type=float, nargs="+", default=[8e-4])
    ap.add_argument("--reference-iterations", type=int, default=30000)
    ap.add_argument("--ritz-vectors", type=int, default=4)
    ap.add_argument("--only-walls", action="store_true", help="only the wall points' summary (minutes)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--tables-from", nargs="+", default=None)
    args = ap.parse_args()
    if args.tables_from:
        print(tables([r for path in args.tables_from for r in read_rows(path)]))
        return
    machine = describe_machine().lstrip("# ")
    print(machine, flush=True)
    params = jc.Params.for_case(args.case, mu_walls=0.0)
    for seed in args.seeds:
        tess = jc.tessellate_cylinder(args.cells, seed=seed)
        scene = make_scene(SCENES[args.scene], args.case, bond_damping="implicit", wall_friction=False,
                           solver=dataclasses.replace(jc.default_solver(args.case), kernel="xla"))
        loading = scene.wall_names.index(next(w.name for w in scene.walls if w.moving))
        for at in args.at:
            res = jc.simulate(tess, scene, params, max_displacement=at, stop_after_peak=None, progress=False)
            model, prm, _ = jc.init(tess, scene, params, dt=res.dt)
            state = jax.tree_util.tree_map(jnp.asarray, res.state)
            ref, _ = timed(solver_of(scene, model, prm, state, jc.Solver(max_iter=args.reference_iterations,
                                                                        relaxation=1.0, kernel="xla")), repeat=1)
            data, start = posed_problem(scene, model, prm, state)
            data = dict(data, params=prm, scene=scene, theta_dt=scene.theta * model.dt)
            head = dict(cells=args.cells, scene=args.scene, case=args.case, seed=seed, at=at, machine=machine,
                        reference=f"apgd {args.reference_iterations}")
            rows = [dict(kind="walls", **wall_points(model, data, ref))]
            if args.only_walls:
                for row in rows:
                    if args.json:
                        append_row(args.json, dict(head, **row))
                print(tables([dict(head, **r) for r in rows]), flush=True)
                continue
            low, high = uniqueness(model, data, ref, loading)
            pf, ps = np.asarray(ref[0][0][0]), np.asarray(start[0][0])
            on_ref, on_start = pf > TINY * pf.max(), ps > TINY * pf.max()
            rows += [dict(kind="unique", low=low, high=high, ref_points=int(on_ref.sum()),
                         start_points=int(on_start.sum()), shared=int((on_ref & on_start).sum()),
                         extra_share=float(ps[on_start & ~on_ref].sum() / ps.sum()))]
            for m in ("all", "closing"):
                rows += cg_study(model, data, start, ref, loading, m, args.ritz_vectors if m == "all" else 0)
            for row in rows:
                row = dict(head, **row)
                if args.json:
                    append_row(args.json, row)
            print(tables([dict(head, **r) for r in rows]), flush=True)


if __name__ == "__main__":
    main()
