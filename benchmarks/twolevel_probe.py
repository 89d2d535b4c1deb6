"""A two-level (coarse-corrected) APGD on one posed step, against APGD: a probe.

    python benchmarks/twolevel_probe.py --cells 500 --case A --at 8e-4 --seeds 0 \
        --smooth 25 50 --cycles 1 3 --aggregates 16 32 64 --json LOG
    python benchmarks/twolevel_probe.py --tables-from LOG

Issue 26's coarse correction in its plainest form. At 100 iterations APGD leaves ~30 % of a
posed step's velocity field unresolved (RESULTS, "Anderson acceleration of a posed step"): the
slow modes of the dual iteration are smooth stress fields, whose net force on each cell is small
(``W = H M^-1 H^T`` nearly annihilates them) although they carry the load from wall to wall.
So the coarse space here is piecewise-constant stress: the cells are grouped into ``A``
aggregates (k-means of the centroids), and each aggregate carries, per family of rows, the six
components of a uniform stress S; a row with frame direction e on a face of normal n and area
a (face points share it by four) gets the impulse ``a e.S n`` if its aggregate is the one of
the face's first cell. Families: the face contact points, the bond dashpot rows, and per wall
and row component one uniform impulse over its points (``12 A + 3 walls`` coarse unknowns).

A cycle: ``--smooth`` APGD iterations (the scene's relaxation, momentum started afresh), then
the Galerkin correction ``P <- proj(P + Z y)``, ``(Z^T (W + C) Z) y = -Z^T g`` on the rows in
contact (face and wall points with a positive normal impulse, every dashpot row), g the rows'
velocities of the dual problem (``u + bias + compliance P``), C the rows' compliances; then
a last ``--smooth`` iterations: ``(cycles + 1) smooth`` iterations in all, compared with APGD at
the same count. The coarse matrix is formed here by applying the operator to every basis vector
(``12 A + 3 walls`` operator applications: a probe's shortcut; a sparse assembly from the cells'
wrenches costs a few iterations); the figures are iterations and errors, not times. Built on the
XLA program, not in the package.

Errors as ``snapshot_solve.py`` (loading wall, any wall, velocity L2, cell-cell impulses),
against APGD with ``--reference-iterations`` (relaxation 1), warm-started like the run.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.cluster.vq import kmeans2

from jaxcrush.dynamics import solver as solver_module
from jaxcrush.dynamics.contacts import relative_velocities

from _log import append_row, read_rows
from anderson_probe import admissible, posed_problem, posed_snapshots, snapshot_arguments
from snapshot_solve import errors, solver_of, timed

# The six symmetric unit tensors of a stress.
_SYM = np.zeros((6, 3, 3))
for _j, (_a, _b) in enumerate([(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2)]):
    _SYM[_j, _a, _b] = _SYM[_j, _b, _a] = 1.0


def aggregates(tess, n_cells_model, count, seed=0):
    """``[n]`` aggregate of each model cell: k-means of the tessellation's centroids."""
    _, label = kmeans2(np.asarray(tess.centroid, float), count, seed=seed, minit="++")
    out = np.zeros(n_cells_model, np.int32)
    out[:len(label)] = label
    return out


def _stress_coefficients(e, n):
    """``[..., 6]`` ``e.S_j n`` for frame rows e and normals n (vectors of ``[...]`` components)."""
    return jnp.stack([sum(_SYM[j, a, b] * e[a] * n[b] for a in range(3) for b in range(3)) for j in range(6)],
                     axis=-1)


def coarse_space(model, data, agg, n_agg):
    """``(Z, Zt, size)``: the coarse basis as a map ``y [size] -> impulses`` (on every row; the
    caller masks it to the rows in contact) and its transpose."""
    c = data["contacts"]
    a_face = jnp.asarray(agg)[model.bond_cells[:, 0]]  # [b]
    area = model.bond_area
    n_face = c.face_frame[0]
    face_coef = jnp.stack([_stress_coefficients(e, n_face) for e in c.face_frame]) * (area / 4.0)[None, :, None]
    d = c.dashpots
    dash_coef = None if d is None else (
        jnp.stack([_stress_coefficients(e, d.frame[0]) for e in d.frame]) * area[None, :, None])  # [c, b, 6]
    n_walls = int(np.max(np.asarray(model.wall_index))) + 1
    m_wall = len(c.wall_frame)
    wall_index = model.wall_index
    sizes = [6 * n_agg, 6 * n_agg if d is not None else 0, n_walls * m_wall]
    size = sum(sizes)

    def split(y):
        yf = y[:sizes[0]].reshape(n_agg, 6)
        yd = y[sizes[0]:sizes[0] + sizes[1]].reshape(n_agg, 6) if d is not None else None
        yw = y[sizes[0] + sizes[1]:].reshape(n_walls, m_wall)
        return yf, yd, yw

    k_points = model.face_mask.shape[1]

    def Z(y):
        yf, yd, yw = split(y)
        face = jnp.sum(face_coef * yf[a_face][None], axis=-1)[:, :, None] * jnp.ones((1, 1, k_points))
        wall = yw[wall_index].T  # [m, w]
        out = (face, wall)
        if d is not None:
            out = out + (jnp.sum(dash_coef * yd[a_face][None], axis=-1),)
        return out

    def Zt(x):
        yf = jax.ops.segment_sum(jnp.sum(face_coef * jnp.sum(x[0], axis=2)[..., None], axis=0), a_face, n_agg)
        yw = jax.ops.segment_sum(x[1].T, wall_index, n_walls)
        parts = [yf.ravel()]
        if d is not None:
            parts.append(jax.ops.segment_sum(jnp.sum(dash_coef * x[2][..., None], axis=0), a_face, n_agg).ravel())
        parts.append(yw.ravel())
        return jnp.concatenate(parts)

    return Z, Zt, size


def dual_gradient(model, data, impulses):
    """The rows' velocities of the dual problem at ``impulses`` (the direction of a projected
    Jacobi step, before the De Saxce term): ``u + bias (+ compliance P)``, a tuple like them."""
    c = data["contacts"]
    u = relative_velocities(model, c, solver_module._velocities(data, impulses))
    face = u[0].at[0].add(data["face_bias"])
    if c.face_compliance is not None:
        face = face.at[0].add(c.face_compliance * impulses[0][0])
    wall = u[1].at[0].add(data["wall_bias"])
    out = (face, wall)
    if c.dashpots is not None:
        rows = c.dashpots
        out = out + (u[2] + rows.decay / jnp.where(rows.rho > 0, rows.rho, 1.0) * impulses[2],)
    return out


def twolevel(scene, model, params, state, smooth, cycles, agg, n_agg):
    """A compiled ``() -> (impulses, v6, iterations, residual)`` of the two-level iteration."""
    sc = scene.replace(solver=dataclasses.replace(scene.solver, kernel="xla"))

    @jax.jit
    def run(state):
        data, start = posed_problem(sc, model, params, state)
        c = data["contacts"]
        Z, Zt, size = coarse_space(model, data, agg, n_agg)
        homogeneous = dict(data, v6_free=jnp.zeros_like(data["v6_free"]), face_bias=0.0 * data["face_bias"],
                           wall_bias=0.0 * data["wall_bias"],
                           contacts=dataclasses.replace(c, wall_speed=jnp.zeros_like(c.wall_speed)))

        def smooth_from(p):
            advance, st = solver_module._method(sc, data, lambda x: solver_module._project_step(sc, data, x), p)
            return jax.lax.fori_loop(0, smooth, lambda _, s: advance(s), st)["p"]

        def masks(p):
            face = (p[0][0] > 0) & data["face_active"]
            wall = (p[1][0] > 0) & data["wall_active"]
            out = (face[None].astype(p[0].dtype), wall[None].astype(p[1].dtype))
            if c.dashpots is not None:
                out = out + (jnp.broadcast_to(c.dashpots.mask, p[2].shape[1:])[None].astype(p[2].dtype),)
            return out

        def correct(p):
            m = masks(p)
            Zm = lambda y: tuple(z * k for z, k in zip(Z(y), m))  # noqa: E731
            Ztm = lambda x: Zt(tuple(a * k for a, k in zip(x, m)))  # noqa: E731
            A = jax.vmap(lambda y: Ztm(dual_gradient(model, homogeneous, Zm(y))))(jnp.eye(size, dtype=p[0].dtype))
            A = 0.5 * (A + A.T)
            diag = jnp.diag(A)
            empty = diag <= 1e-14 * jnp.max(diag)
            A = A + jnp.diag(jnp.where(empty, 1.0, 1e-10 * diag))
            rhs = jnp.where(empty, 0.0, -Ztm(dual_gradient(model, data, p)))
            y = jnp.linalg.solve(A, rhs)
            return admissible(sc, data, tuple(a + b for a, b in zip(p, Zm(y))))

        p = start
        for _ in range(cycles):
            p = correct(smooth_from(p))
        p = smooth_from(p)
        return p, solver_module._velocities(data, p), (cycles + 1) * smooth, jnp.zeros(())

    return lambda: run(state)


def diagnose(tess, scene, model, params, state, counts, n_aggs):
    """Per APGD count k, what the coarse space can do for the iterate P_k of the posed step:
    the share of the dual objective's gap to the reference (``counts[-1]`` iterations) that the
    Galerkin correction closes, for each aggregate count; the share of the error's linear
    kinetic energy (the cells' velocity error, mass-weighted) that the aggregates' rigid
    motions span (a least-squares fit per aggregate); and the velocity error's linear and
    angular parts, relative to the reference's (the ``velocity`` error of the table mixes them,
    in d / tau and 1 / tau). A list of dicts."""
    sc = scene.replace(solver=dataclasses.replace(scene.solver, kernel="xla"))
    data, start = posed_problem(sc, model, params, state)
    c = data["contacts"]
    homogeneous = dict(data, v6_free=jnp.zeros_like(data["v6_free"]), face_bias=0.0 * data["face_bias"],
                       wall_bias=0.0 * data["wall_bias"],
                       contacts=dataclasses.replace(c, wall_speed=jnp.zeros_like(c.wall_speed)))

    @functools.partial(jax.jit, static_argnums=1)
    def apgd(p, k):
        advance, st = solver_module._method(sc, data, lambda x: solver_module._project_step(sc, data, x), p)
        return jax.lax.fori_loop(0, k, lambda _, s: advance(s), st)["p"]

    def in_contact(p):
        out = (data["face_active"][None] * 1.0, data["wall_active"][None] * 1.0)
        return out + ((jnp.broadcast_to(c.dashpots.mask, p[2].shape[1:])[None] * 1.0,) if len(p) > 2 else ())

    zero = tuple(jnp.zeros_like(a) for a in start)
    linear = dual_gradient(model, data, zero)

    def objective(p):  # the dual problem's 0.5 P.(W + C) P + q.P on the rows in contact
        p = tuple(a * m for a, m in zip(p, in_contact(p)))
        quad = dual_gradient(model, homogeneous, p)
        return sum(jnp.sum(a * (0.5 * b + q)) for a, b, q in zip(p, quad, linear))

    ref = apgd(start, counts[-1])
    v_ref = np.asarray(solver_module._velocities(data, ref))
    f_ref = float(objective(ref))
    nc = len(tess.centroid)
    mass = np.asarray(model.mass)[:nc]
    centroid = np.asarray(tess.centroid)
    labels = {n: aggregates(tess, model.mass.shape[0], n) for n in n_aggs}
    rows = []
    for k in counts[:-1]:
        p = apgd(start, k)
        dv = np.asarray(solver_module._velocities(data, p)) - v_ref
        row = dict(iterations=k, gap=float(objective(p)) - f_ref,
                   linear=float(np.linalg.norm(dv[:, :3]) / np.linalg.norm(v_ref[:, :3])),
                   angular=float(np.linalg.norm(dv[:, 3:]) / np.linalg.norm(v_ref[:, 3:])))
        energy = np.sum(mass[:, None] * dv[:nc, :3] ** 2)
        m = (((p[0][0] > 0) & data["face_active"])[None] * 1.0, ((p[1][0] > 0) & data["wall_active"])[None] * 1.0)
        m = m + in_contact(p)[2:]
        for n_agg, agg in labels.items():
            Z, Zt, size = coarse_space(model, data, agg, n_agg)
            Zm = lambda y: tuple(z * w for z, w in zip(Z(y), m))  # noqa: E731
            Ztm = lambda x: Zt(tuple(a * w for a, w in zip(x, m)))  # noqa: E731
            A = jax.jit(lambda: jax.vmap(lambda y: Ztm(dual_gradient(model, homogeneous, Zm(y))))(
                jnp.eye(size, dtype=p[0].dtype)))()
            diag = jnp.diag(A)
            empty = diag <= 1e-14 * jnp.max(diag)
            y = jnp.linalg.solve(0.5 * (A + A.T) + jnp.diag(jnp.where(empty, 1.0, 1e-10 * diag)),
                                 jnp.where(empty, 0.0, -Ztm(dual_gradient(model, data, p))))
            row[f"closed A={n_agg}"] = 1.0 - (float(objective(tuple(a + b for a, b in zip(p, Zm(y))))) - f_ref) / row["gap"]
            left = 0.0
            for a in range(n_agg):
                idx = np.flatnonzero(agg[:nc] == a)
                r = centroid[idx] - np.average(centroid[idx], axis=0, weights=mass[idx])
                basis = np.zeros((len(idx), 3, 6))
                basis[:, :, :3] = np.eye(3)
                basis[:, :, 3:] = np.cross(np.eye(3)[None, :, :], r[:, None, :]).transpose(0, 2, 1)  # e_j x r
                w = np.sqrt(mass[idx])[:, None, None]
                fit, *_ = np.linalg.lstsq((w * basis).reshape(-1, 6), (w[:, :, 0] * dv[idx, :3]).ravel(), rcond=None)
                left += np.sum(((w * basis).reshape(-1, 6) @ fit - (w[:, :, 0] * dv[idx, :3]).ravel()) ** 2)
            row[f"rigid A={n_agg}"] = float(1.0 - left / energy)
        rows.append(row)
    return rows


def tables(rows) -> str:
    """Per iteration count and method, over the snapshots: mean |loading wall| error, the
    largest, and the mean velocity error."""
    diag = [r for r in rows if r.get("kind") == "diagnose"]
    rows = [r for r in rows if r.get("kind") != "diagnose"]
    snapshots = sorted({(r["seed"], r["at"]) for r in rows})
    lines = [f"{len(snapshots)} snapshots (seed, d): {snapshots}", "",
             "| iterations | method | loading wall, mean abs | largest | velocity (L2), mean | faces, mean |",
             "|---|---|---|---|---|---|"]
    for k in sorted({r["iterations"] for r in rows}):
        for name in sorted({r["setting"] for r in rows if r["iterations"] == k}):
            got = [r for r in rows if r["iterations"] == k and r["setting"] == name]
            wall = [abs(r["wall"]) for r in got]
            lines.append(f"| {k} | {name} | {100 * sum(wall) / len(wall):.2f} % | {100 * max(wall):.2f} % | "
                         f"{100 * sum(r['velocity'] for r in got) / len(got):.1f} % | "
                         f"{100 * sum(r['faces'] for r in got) / len(got):.1f} % |")
    if diag:
        n_aggs = sorted({int(k.split("=")[1]) for r in diag for k in r if k.startswith("closed A=")})
        lines += ["", f"Diagnosis over {len({(r['seed'], r['at']) for r in diag})} snapshots (means): the share of "
                  "APGD's dual objective gap closed by one Galerkin correction, the share of the linear "
                  "velocity error's kinetic energy spanned by the aggregates' rigid motions, and the linear "
                  "and angular velocity errors.", "",
                  "| APGD iterations | " + " | ".join(f"gap closed, A = {n}" for n in n_aggs) + " | "
                  + " | ".join(f"rigid share, A = {n}" for n in n_aggs) + " | linear velocity | angular velocity |",
                  "|---|" + "---|" * (2 * len(n_aggs) + 2)]
        for k in sorted({r["iterations"] for r in diag}):
            got = [r for r in diag if r["iterations"] == k]
            mean = lambda key: sum(r[key] for r in got) / len(got)  # noqa: E731
            lines.append(f"| {k} | " + " | ".join(f"{100 * mean(f'closed A={n}'):.1f} %" for n in n_aggs) + " | "
                         + " | ".join(f"{100 * mean(f'rigid A={n}'):.0f} %" for n in n_aggs)
                         + f" | {100 * mean('linear'):.1f} % | {100 * mean('angular'):.1f} % |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    snapshot_arguments(ap)
    ap.add_argument("--smooth", type=int, nargs="+", default=[25, 50])
    ap.add_argument("--cycles", type=int, nargs="+", default=[1, 3])
    ap.add_argument("--aggregates", type=int, nargs="+", default=[32])
    ap.add_argument("--diagnose", type=int, nargs="+", default=None, metavar="K",
                    help="also diagnose the APGD iterates of these counts (``diagnose``)")
    args = ap.parse_args()
    if args.tables_from:
        print(tables([r for path in args.tables_from for r in read_rows(path)]))
        return
    for snap in posed_snapshots(args):
        tess, scene, model, params, state = (snap[k] for k in ("tess", "scene", "model", "params", "state"))
        head = snap["head"]
        if args.diagnose:
            for row in diagnose(tess, scene, model, params, state,
                                sorted(args.diagnose) + [args.reference_iterations], args.aggregates):
                row = dict(head, kind="diagnose", **row)
                if args.json:
                    append_row(args.json, row)
                print("  diagnose", {k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()
                                     if k not in head}, flush=True)
        counts = sorted({(c + 1) * s for c in args.cycles for s in args.smooth})
        settings = {}
        for k in counts:
            settings[(k, f"apgd relaxation={scene.solver.relaxation}")] = solver_of(
                scene, model, params, state, dataclasses.replace(scene.solver, max_iter=k, kernel="xla"))
        for n_agg in args.aggregates:
            agg = aggregates(tess, model.mass.shape[0], n_agg, seed=head["seed"])
            for c in args.cycles:
                for s in args.smooth:
                    settings[((c + 1) * s, f"two-level A={n_agg} smooth={s} cycles={c}")] = twolevel(
                        scene, model, params, state, s, c, agg, n_agg)
        for (k, name), fn in sorted(settings.items()):
            out, ms = timed(fn, repeat=1)
            row = dict(head, iterations=k, setting=name, ms=ms,
                       **errors(out, snap["ref"], model.wall_index, snap["loading"]))
            if args.json:
                append_row(args.json, row)
            print(f"  {k:5d} {name:>40}: wall {100 * row['wall']:+.3f} %  walls {100 * row['walls']:.3f} %  "
                  f"velocity {100 * row['velocity']:.2f} %  faces {100 * row['faces']:.1f} %  {ms:.0f} ms",
                  flush=True)


if __name__ == "__main__":
    main()
