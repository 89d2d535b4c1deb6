"""A probe of the primal (velocity) formulation for one posed step, as in MuJoCo and Drake's
SAP: Newton on the cells' velocities, not a solver option of the package.

    python benchmarks/primal_newton_probe.py --cells 200 --case B --at 4e-4 --eps 1e-2 1e-3 1e-4 \
        --omega 0.5 --json LOG

The step is posed as ``snapshot_solve.py`` poses it (the run of the scene stopped when the
loading wall has travelled ``--at`` d). Its rows are taken from the package's own operators:
the Jacobian J (and the wall's speed, its constant part) by forward differentiation of
``relative_velocities``, checked against the transpose ``impulses_to_cells``. Every contact
point gets an isotropic compliance ``r = eps W_nn`` (W_nn its normal row's effective inverse
mass), which makes the convex problem of the step (Coulomb's cone with the De Saxce shift s
held fixed, bias ``b + s`` on the normal row) the unconstrained minimum of

    l(v) = 1/2 |v - v_free|_M^2 + 1/2 v.K_d v + sum_points r/2 |proj_K(-(J v + b + s) / r)|^2,

K_d the implicit dashpots' ``J_d^T a J_d``. Newton: ``H = M + K_d + J^T G J`` (G the cone
projection's derivative over r, per point), a sparse LU (scipy's SuperLU) and an exact line
search; the De Saxce shift ``s = mu |u_t|`` is then updated (relaxed by ``--omega``) and the
convex problem solved again, until s settles (``--max-outer``). Measured against a very long
APGD solve of the rigid step (``--reference-iterations``): the loading wall's normal impulse
and the velocities, per outer iteration.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import jaxcrush as jc
from jaxcrush.dynamics.contacts import impulses_to_cells, relative_velocities
from jaxcrush.dynamics.step import pose
from jaxcrush.model.prepare import host_model

from _machine import describe_machine
from error_vs_runtime import SCENES, make_scene
from snapshot_solve import snapshot, solver_of


def cone(y, mu):
    """The projection of ``y [p, m]`` onto ``{|y_t| <= mu y_n}`` (m = 3; m = 1: y_n >= 0) and
    its Jacobian ``[p, m, m]``."""
    if y.shape[1] == 1:
        pos = y[:, 0] > 0
        return np.where(pos, y[:, 0], 0.0)[:, None], pos[:, None, None].astype(float)
    yn, yt = y[:, 0], y[:, 1:]
    nt = np.linalg.norm(yt, axis=1)
    inside, polar = nt <= mu * yn, mu * nt <= -yn
    side = ~inside & ~polar
    t = yt / np.where(nt > 0, nt, 1.0)[:, None]
    a = (yn + mu * nt) / (1 + mu * mu)
    proj = np.where(inside[:, None], y, 0.0)
    proj[side, 0], proj[side, 1:] = a[side], mu * a[side, None] * t[side]
    jac = np.zeros((len(y), 3, 3))
    jac[inside] = np.eye(3)
    e = np.concatenate([np.ones((len(y), 1)), mu * t], axis=1)
    on_side = e[:, :, None] * e[:, None, :] / (1 + mu * mu)
    on_side[:, 1:, 1:] += (mu * a / np.where(nt > 0, nt, 1.0))[:, None, None] * (np.eye(2) - t[:, :, None] * t[:, None, :])
    jac[side] = on_side[side]
    return proj, jac


class PosedRows:
    """The posed step's rows as sparse matrices: ``groups`` (face points, wall points), each
    ``(J [p m, 6n], bias [p], mu, m)`` over the active points; ``M``, ``M_inv``, ``K_d``;
    ``v_free [6n]``."""

    def __init__(self, scene, model, params, state):
        posed = jax.jit(lambda st: pose(scene, model, params, st))(state)
        c = posed.contacts
        n = model.mass.shape[0]
        self.n = n

        def rel(v):
            return relative_velocities(model, c, v.reshape(n, 6))

        zero = jnp.zeros(6 * n)
        jac, offset = jax.jacfwd(rel)(zero), rel(zero)  # offset: the walls' speed
        self.v_free = np.asarray(jnp.concatenate([posed.v_free, posed.w_free], axis=1)).ravel()
        self._check_transpose(model, c, jac)
        mass = np.asarray(model.mass)
        inv_i = np.moveaxis(np.array([[np.asarray(posed.inv_inertia[r][k]) for k in range(3)] for r in range(3)]), 2, 0)
        blocks = np.zeros((n, 6, 6))
        blocks[:, :3, :3] = mass[:, None, None] * np.eye(3)
        blocks[:, 3:, 3:] = np.linalg.inv(inv_i)
        self.M = sp.block_diag(list(blocks), format="csr")
        self.M_inv = sp.block_diag(list(np.linalg.inv(blocks)), format="csr")
        theta_dt, beta = scene.theta * model.dt, scene.contact_correction
        self.face_mask, self.wall_mask = np.asarray(c.face_mask), np.asarray(c.wall_mask)
        self.wall_index = np.asarray(model.wall_index)
        self.groups = []
        for j, gap, mask, mu in ((0, c.face_gap, self.face_mask, params.mu_cells),
                                 (1, c.wall_gap, self.wall_mask, params.mu_walls)):
            g = np.asarray(gap)
            bias = (np.maximum(g, 0) + beta * np.minimum(g, 0)) / theta_dt + np.asarray(offset[j][0])
            rows = np.moveaxis(np.asarray(jac[j]), 0, -2)[mask]  # [p, m, 6n]
            self.groups.append((sp.csr_matrix(rows.reshape(-1, 6 * n)), bias[mask], float(mu), rows.shape[1]))
        self.K_d = sp.csr_matrix((6 * n, 6 * n))
        if c.dashpots is not None:
            d = c.dashpots
            keep = np.asarray(d.mask)
            jd = sp.csr_matrix(np.moveaxis(np.asarray(jac[2]), 0, 1)[keep].reshape(-1, 6 * n))
            a = np.asarray(d.rho / d.decay).T[keep].ravel()  # the dashpot impulse is -a U
            self.K_d = (jd.T @ sp.diags(a) @ jd).tocsr()

    @staticmethod
    def _check_transpose(model, c, jac):
        rng = np.random.default_rng(0)
        imp = tuple(rng.normal(size=x.shape[:-1]) for x in jac)
        masks = (c.face_mask, c.wall_mask) + ((c.dashpots.mask,) if c.dashpots is not None else ())
        cells = np.asarray(impulses_to_cells(model, c, tuple(jnp.asarray(x) for x in imp))).ravel()
        mine = sum(np.tensordot(np.asarray(jm), i * np.asarray(mk), axes=(tuple(range(i.ndim)), tuple(range(i.ndim))))
                   for jm, i, mk in zip(jac, imp, masks))
        err = np.abs(cells - mine).max() / np.abs(cells).max()
        if err > 1e-12:
            raise SystemExit(f"J^T from relative_velocities differs from impulses_to_cells by {err:.3g}")

    def wall_impulses(self, wall_points):
        """Per wall ``[walls, m]`` from the active wall points' impulses ``[p, m]``."""
        full = np.zeros((len(self.wall_mask), wall_points.shape[1]))
        full[self.wall_mask] = wall_points
        return np.array([full[self.wall_index == i].sum(axis=0) for i in range(self.wall_index.max() + 1)])


def newton(rows, r, s, v, max_newton, tol=1e-12):
    """Newton with an exact line search on l(v) for the shifts ``s``; ``(v, iterations, solve s)``."""
    def gradient(vv, hessian):
        g, h = rows.M @ (vv - rows.v_free) + rows.K_d @ vv, rows.M + rows.K_d
        for (jm, bias, mu, m), rg, sg in zip(rows.groups, r, s):
            u = (jm @ vv).reshape(-1, m)
            u[:, 0] += bias + sg
            proj, jac = cone(-u / rg[:, None], mu)
            g = g - jm.T @ proj.ravel()
            if hessian:
                h = h + jm.T @ sp.block_diag(list(jac / rg[:, None, None]), format="csr") @ jm
        return g, h

    solve_s = 0.0
    for it in range(1, max_newton + 1):
        g, h = gradient(v, True)
        t0 = time.perf_counter()
        dv = -spla.splu(h.tocsc(), permc_spec="MMD_AT_PLUS_A").solve(g)
        solve_s += time.perf_counter() - t0
        if g @ dv >= 0:
            break

        def slope(alpha):
            return gradient(v + alpha * dv, False)[0] @ dv

        lo, hi = 0.0, 1.0
        while slope(hi) < 0 and hi < 64:
            lo, hi = hi, 2 * hi
        for _ in range(40):
            if hi - lo < 1e-6 * hi:
                break
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if slope(mid) < 0 else (lo, mid)
        step = 0.5 * (lo + hi) * dv
        v = v + step
        if np.linalg.norm(step) <= tol * np.linalg.norm(v):
            break
    return v, it, solve_s


def solve_primal(rows, eps, omega, max_outer, max_newton, each_outer, v):
    """The De Saxce fixed point around ``newton`` from the velocities ``v [6n]`` (the shifts
    from them); ``each_outer(outer, v, wall points, newton iterations, their LU time s)``."""
    r = [eps * np.einsum("px,px->p", (jm[::m] @ rows.M_inv).toarray(), jm[::m].toarray()) for jm, _, _, m in rows.groups]
    def shifts(v):
        return [mu * np.linalg.norm((jm @ v).reshape(-1, m)[:, 1:], axis=1) if m > 1 else np.zeros(len(bias))
                for jm, bias, mu, m in rows.groups]

    s = shifts(v)
    for outer in range(max_outer):
        v, iters, lu_s = newton(rows, r, s, v, max_newton)
        u_wall = (rows.groups[1][0] @ v).reshape(-1, rows.groups[1][3])
        u_wall[:, 0] += rows.groups[1][1] + s[1]
        each_outer(outer, v, cone(-u_wall / r[1][:, None], rows.groups[1][2])[0], iters, lu_s)
        new = shifts(v)
        change = max(float(np.abs(a - b).max(initial=0.0)) for a, b in zip(new, s))
        size = max(float(np.abs(a).max(initial=0.0)) for a in new)
        s = [a + omega * (b - a) for a, b in zip(s, new)]
        if change <= 1e-9 * max(size, 1e-300):
            break
    return v


def lu_cost(sizes, seed=0, repeat=3):
    """Median ms of a SuperLU factorisation of a Newton matrix's pattern at each N: the cells'
    6 x 6 mass blocks plus, per face, 12 random rows coupling its two cells (the face points'
    n, t, s rows), as stiff as the probe's eps = 1e-6 rows."""
    rng = np.random.default_rng(seed)
    out = {}
    for n_cells in sizes:
        host = host_model(jc.tessellate_cylinder(n_cells, seed=seed), jc.Scene.diametral("B"))[0]
        pairs = np.asarray(host.bond_cells)
        n = int(np.asarray(host.mass).shape[0])
        rows = 12 * len(pairs)
        cols = np.concatenate([6 * pairs[:, :1] + np.arange(6), 6 * pairs[:, 1:] + np.arange(6)], axis=1)  # [b, 12]
        j = sp.csr_matrix((rng.normal(size=(rows, 12)).ravel(), (np.repeat(np.arange(rows), 12),
                           np.repeat(cols, 12, axis=0).ravel())), shape=(rows, 6 * n))
        h = (sp.eye(6 * n) + 1e6 * (j.T @ j)).tocsc()
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            spla.splu(h, permc_spec="MMD_AT_PLUS_A")
            times.append(time.perf_counter() - t0)
        out[n_cells] = (6 * n, h.nnz, 1e3 * float(np.median(times)))
        print(f"N = {n_cells}: {6 * n} unknowns, {h.nnz} nonzeros, SuperLU {out[n_cells][2]:.1f} ms", flush=True)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, default=200)
    ap.add_argument("--scene", default="alpha60", choices=list(SCENES))
    ap.add_argument("--case", default="B", choices=["A", "B"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bond-damping", default="implicit", choices=["explicit", "implicit"])
    ap.add_argument("--at", type=float, default=4e-4)
    ap.add_argument("--eps", type=float, nargs="+", default=[1e-2, 1e-3, 1e-4])
    ap.add_argument("--omega", type=float, default=0.5, help="relaxation of the De Saxce shift's update")
    ap.add_argument("--max-outer", type=int, default=30)
    ap.add_argument("--max-newton", type=int, default=60)
    ap.add_argument("--start", default="free", choices=["free", "previous"],
                    help="Newton's first iterate: the free velocities, or the previous step's (a warm start)")
    ap.add_argument("--reference-iterations", type=int, default=30000)
    ap.add_argument("--json", help="the log, one JSON line per outer iteration (appended)")
    ap.add_argument("--lu-sizes", type=int, nargs="+", help="only time SuperLU on the Newton matrix's pattern at these N")
    args = ap.parse_args()
    if args.lu_sizes:
        lu_cost(args.lu_sizes)
        return
    if not args.json:
        raise SystemExit("--json LOG is needed to run the probe (or --lu-sizes N ...)")
    machine = describe_machine().lstrip("# ")
    tess = jc.tessellate_cylinder(args.cells, seed=args.seed)
    scene = make_scene(SCENES[args.scene], args.case, bond_damping=args.bond_damping, contact_stiffness=None)
    loading = scene.wall_names.index(next(w.name for w in scene.walls if w.moving))
    model, params, state, res = snapshot(tess, scene, args.at)
    rows = PosedRows(scene, model, params, state)
    ref = jax.block_until_ready(solver_of(scene, model, params, state, jc.Solver(max_iter=args.reference_iterations))())
    ref_walls = rows.wall_impulses(np.asarray(ref[0][1]).T[rows.wall_mask])
    ref_v = np.asarray(ref[1]).ravel()
    head = dict(cells=args.cells, scene=args.scene, case=args.case, seed=args.seed, damping=args.bond_damping,
                at=args.at, step=int(res.steps), omega=args.omega, start=args.start, machine=machine,
                reference=f"apgd {args.reference_iterations}")
    start = rows.v_free
    if args.start == "previous":
        start = np.asarray(jnp.concatenate([state.velocity, state.angular_velocity], axis=1)).ravel()
    print(machine, f"\nstep {res.steps}, dt {res.dt:.3g}, {rows.n} cells", flush=True)
    for eps in args.eps:
        t0, total = time.perf_counter(), [0]

        def each_outer(outer, v, wall_points, iters, lu_s):
            total[0] += iters
            walls = rows.wall_impulses(wall_points)
            row = dict(head, eps=eps, outer=outer, newton=iters, newton_total=total[0], s=time.perf_counter() - t0,
                       lu_ms=1e3 * lu_s / iters,
                       wall=float(walls[loading, 0] / ref_walls[loading, 0] - 1),
                       velocity=float(np.linalg.norm(v - ref_v) / np.linalg.norm(ref_v)))
            with open(args.json, "a") as f:
                f.write(json.dumps(row) + "\n")
            print(f"eps {eps:g} outer {outer}: newton {iters} ({total[0]} in all), wall {100 * row['wall']:+.3f} %, "
                  f"velocity {100 * row['velocity']:.2f} %", flush=True)

        solve_primal(rows, eps, args.omega, args.max_outer, args.max_newton, each_outer, start.copy())


if __name__ == "__main__":
    main()
