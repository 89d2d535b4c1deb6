"""The contact solver's iterations against a slow dense float64 reference.

The reference builds the contact Jacobian H ``[rows, 6 n]`` and the inverse mass matrix of the
cells explicitly (numpy, row by row) and iterates the documented maps on them: the projected
Jacobi map ``J(P) = proj_K(P - rho (H v(P) + b))`` with ``v(P) = v_free + M^-1 H^T P``, and
APGD with its per-point gradient restart (``dynamics.solver``). The device solver must give
the same impulses after a few dozen iterations to round-off: whatever layout, fusion or
reduction order the kernels use, they compute this.
"""

import dataclasses
import functools

import jax
import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush.dynamics import vec
from jaxcrush.dynamics.scan import run_records
from jaxcrush.dynamics.solver import CLOSING_MARGIN, solve_contacts
from jaxcrush.dynamics.state import initial_state
from jaxcrush.dynamics.step import pose
from jaxcrush.model.prepare import prepare

ITERATIONS = 40


def _posed(case, alpha_deg=60.0, steps=40, **scene_changes):
    """``(scene, model, params, posed)``: the posed step after ``steps`` loading steps. Shared
    by the tests that ask for the same scene (each loading run compiles its own program)."""
    return _posed_once(case, alpha_deg, steps, tuple(sorted(scene_changes.items())))


@functools.lru_cache(maxsize=None)
def _posed_once(case, alpha_deg, steps, scene_changes):
    scene_changes = dict(scene_changes)
    tess = jc.tessellate_cylinder(30, seed=3)
    scene = jc.Scene.three_contacts(np.deg2rad(alpha_deg), case, **scene_changes)
    # The posed wall steps divide by all of a cell's points on the wall, the reference's rule;
    # the closing points' steps are checked against it (``_closing_wall_rho``).
    scene = scene.replace(solver=dataclasses.replace(scene.solver, wall_multiplicity="all"))
    params = jc.Params.for_case(case)
    if not scene.wall_friction:
        params = params.replace(mu_walls=0.0)
    model, params, _ = prepare(tess, scene, params)
    state = initial_state(model, scene)
    # Load the grain for a while so that contacts are closed, sticking and slipping.
    state, _ = run_records(scene, model, params, state, 1, steps)
    posed = jax.jit(pose, static_argnums=0)(scene, model, params, state)
    return scene, model, params, posed


def _rows(model, contacts):
    """Dense rows of the contact Jacobian: a list of groups (face, wall, bond), each
    ``[m, points, 6 n]`` (``m`` frame rows per point) with the points' offsets ``[m, points]``."""
    n = model.mass.shape[0]
    p, q = np.asarray(model.bond_cells[:, 0]), np.asarray(model.bond_cells[:, 1])
    a = lambda x: np.asarray(x)  # noqa: E731
    groups = []
    frame, ang = contacts.face_frame, contacts.face_ang
    b, k = a(contacts.face_gap).shape
    h = np.zeros((len(frame), b, k, 6 * n))
    for m in range(len(frame)):
        for i in range(3):
            e = a(frame[m][i])[:, None] * np.ones((1, k))
            for f in range(b):
                h[m, f, :, 6 * q[f] + i] += e[f]
                h[m, f, :, 6 * p[f] + i] -= e[f]
                h[m, f, :, 6 * q[f] + 3 + i] += a(ang[1][m][i])[f]
                h[m, f, :, 6 * p[f] + 3 + i] -= a(ang[0][m][i])[f]
    groups.append((h.reshape(len(frame), b * k, 6 * n), np.zeros((len(frame), b * k))))
    c = np.asarray(model.wall_cell)
    w = c.shape[0]
    h = np.zeros((len(contacts.wall_frame), w, 6 * n))
    for m in range(len(contacts.wall_frame)):
        for i in range(3):
            h[m, np.arange(w), 6 * c + i] = a(contacts.wall_frame[m][i])
            h[m, np.arange(w), 6 * c + 3 + i] = a(contacts.wall_ang[m][i])
    offset = np.zeros((len(contacts.wall_frame), w))
    offset[0] = -a(contacts.wall_speed)
    groups.append((h, offset))
    if contacts.dashpots is not None:
        d = contacts.dashpots
        h = np.zeros((len(d.frame), b, 6 * n))
        for m in range(len(d.frame)):
            for i in range(3):
                h[m, np.arange(b), 6 * q + i] += a(d.frame[m][i])
                h[m, np.arange(b), 6 * p + i] -= a(d.frame[m][i])
                h[m, np.arange(b), 6 * q + 3 + i] += a(d.ang[1][m][i])
                h[m, np.arange(b), 6 * p + 3 + i] -= a(d.ang[0][m][i])
        groups.append((h, np.zeros((len(d.frame), b))))
    return groups


def _inverse_mass(model, inv_inertia):
    n = model.mass.shape[0]
    minv = np.zeros((6 * n, 6 * n))
    rows = np.stack([np.stack([np.asarray(x) for x in row], axis=-1) for row in vec.rows(inv_inertia)], axis=-2)
    for c in range(n):
        minv[6 * c:6 * c + 3, 6 * c:6 * c + 3] = np.eye(3) / float(model.mass[c])
        minv[6 * c + 3:6 * c + 6, 6 * c + 3:6 * c + 6] = rows[c]
    return minv


def _cone(x, mu):
    """Projection of ``x [3, points]`` onto ``{|x_t| <= mu x_n}``, point by point."""
    out = np.zeros_like(x)
    for j in range(x.shape[1]):
        xn, xt = x[0, j], x[1:, j]
        nt = np.linalg.norm(xt)
        if nt <= mu * xn:
            out[:, j] = x[:, j]
        elif mu * nt <= -xn:
            out[:, j] = 0.0
        else:
            side = (xn + mu * nt) / (1.0 + mu * mu)
            out[0, j] = side
            out[1:, j] = mu * side * xt / nt
    return out


def reference_solve(scene, model, params, posed, method, iterations, restart="point", restarts=None,
                    coefficients="float64"):
    """The impulses after ``iterations`` of ``method`` ("jacobi" or "apgd", with its
    ``restart`` "point" or "global") from the warm start, computed on the dense operators
    (either contact law); the iterations at which a global restart happened are appended
    to ``restarts``. ``coefficients="float32"``: the problem with the rows' entries, offsets,
    biases, steps, compliances and friction coefficients rounded to float32."""
    contacts = posed.contacts
    rnd = (lambda x: np.asarray(x, np.float32).astype(np.float64)) if coefficients == "float32" else np.asarray
    groups = [(rnd(h), rnd(off)) for h, off in _rows(model, contacts)]
    minv = _inverse_mass(model, posed.inv_inertia)
    v_free = np.concatenate([np.asarray(posed.v_free), np.asarray(posed.w_free)], axis=1).ravel()
    theta_dt = scene.theta * float(model.dt)
    beta_c = scene.contact_correction

    def bias(g):
        return (np.maximum(g, 0.0) + beta_c * np.minimum(g, 0.0)) / theta_dt

    b_, k_ = np.asarray(contacts.face_gap).shape
    mask = [np.asarray(contacts.face_mask).ravel(), np.asarray(contacts.wall_mask)]
    rho = [rnd(np.broadcast_to(np.asarray(contacts.face_rho), (b_, k_)).ravel()), rnd(contacts.wall_rho)]
    gap_bias = [rnd(bias(np.asarray(contacts.face_gap).ravel())), rnd(bias(np.asarray(contacts.wall_gap)))]
    mu = [float(rnd(params.mu_cells)), float(rnd(params.mu_walls))]
    friction = [scene.cell_friction, scene.wall_friction]
    compliance = [None if contacts.face_compliance is None else rnd(contacts.face_compliance).ravel(), None]
    start = [np.asarray(posed.start[0]).reshape(-1, b_ * k_), np.asarray(posed.start[1])] + [
        np.asarray(s) for s in posed.start[2:]]
    if scene.contact_law == "velocity":
        # Moreau's law: no bias; a point takes part where its free motion closes the gap.
        u_free = [np.einsum("mpr,r->mp", h, v_free) + off for h, off in groups[:2]]
        gaps = [np.asarray(contacts.face_gap).ravel(), np.asarray(contacts.wall_gap)]
        mask = [mask[j] & (gaps[j] + theta_dt * u_free[j][0] <= 0) for j in range(2)]
        gap_bias = [0.0, 0.0]
    start = [np.where(mask[j], start[j], 0.0) for j in range(2)] + start[2:]

    def jacobi_map(imp):
        v = v_free + minv @ sum(np.einsum("mpr,mp->r", h, x) for (h, _), x in zip(groups, imp))
        u = [np.einsum("mpr,r->mp", h, v) + off for h, off in groups]
        new = []
        for j in range(2):
            un = u[j][0] + gap_bias[j]
            if compliance[j] is not None:
                un = un + compliance[j] * imp[j][0]
            if friction[j]:
                slip = np.linalg.norm(u[j][1:], axis=0)
                x = np.concatenate([(imp[j][0] - rho[j] * (un + mu[j] * slip))[None], imp[j][1:] - rho[j] * u[j][1:]])
                out = _cone(x, mu[j])
            else:
                out = np.maximum(imp[j][0] - rho[j] * un, 0.0)[None]
            new.append(np.where(mask[j], out, 0.0))
        if len(imp) > 2:
            d = contacts.dashpots
            q_new = imp[2] - rnd(d.rho) * u[2] - rnd(d.decay) * imp[2]
            new.append(np.where(np.asarray(d.mask), q_new, 0.0))
        return new

    if method == "jacobi":
        p = start
        for _ in range(iterations):
            p = jacobi_map(p)
        return p
    p, y, t = start, start, 1.0
    for it in range(iterations):
        new = jacobi_map(y)
        t_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
        beta = (t - 1.0) / t_next
        if restart == "global":
            if sum(np.sum((yy - nn) * (nn - pp)) for nn, pp, yy in zip(new, p, y)) > 0:
                beta, t_next = 0.0, 1.0
                if restarts is not None:
                    restarts.append(it)
            y = [nn + beta * (nn - pp) for nn, pp in zip(new, p)]
        else:
            turn = [np.sum((yy - nn) * (nn - pp), axis=0) > 0 for nn, pp, yy in zip(new, p, y)]
            y = [nn + np.where(tt, 0.0, beta) * (nn - pp) for nn, pp, tt in zip(new, p, turn)]
        p, t = new, t_next
    return p


_POINT_RESTART = [
    ("B", "apgd", {}, "point"),
    ("B", "jacobi", {}, "point"),
    ("A", "apgd", {}, "point"),  # implicit dashpots: the bond rows of the same solve
    ("A", "jacobi", {"bond_damping": "explicit"}, "point"),
    ("B", "apgd", {"contact_stiffness": 5.0}, "point"),
    ("B", "apgd", {"contact_law": "velocity"}, "point"),
    ("A", "apgd", {"points_per_face": 1, "wall_friction": False}, "point"),
]


# Both kernels (``Solver.kernel``): the XLA program and the fused C++ one; the kernel runs the
# point restart only (the global restart is refused: tests/test_solver_kernel.py).
@pytest.mark.parametrize("case, method, changes, restart, kernel", [
    *[(*row, "xla") for row in _POINT_RESTART],
    *[(*row, "native") for row in _POINT_RESTART],
    # Restarts of the whole vector come late (the first at iteration 383 here; none in 1500
    # iterations of the rigid problem at this size): compared over 400 iterations.
    ("B", "apgd", {"contact_stiffness": 5.0}, "global", "xla"),
])
def test_solver_iterates_match_the_dense_reference(case, method, changes, restart, kernel):
    scene, model, params, posed = _posed(case, **changes)
    iterations = 400 if restart == "global" else ITERATIONS
    scene = scene.replace(solver=dataclasses.replace(scene.solver, method=method, max_iter=iterations, tol=0.0,
                                                     restart=restart, kernel=kernel))
    solve = jax.jit(lambda *a: solve_contacts(*a[:3], scene, *a[3:], model.dt)[0])
    got = solve(model, posed.contacts, params, posed.v_free, posed.w_free, posed.inv_inertia, posed.start)
    restarts = []
    want = reference_solve(scene, model, params, posed, method, iterations, restart, restarts)
    if restart == "global":
        assert restarts, "no global restart in the iterations compared: the test sees nothing"
    assert float(np.abs(np.asarray(got[1])).max()) > 0, "no wall contact carries load: the test sees nothing"
    for j, (g, w) in enumerate(zip(got, want)):
        g = np.asarray(g).reshape(w.shape)
        scale = np.abs(w).max()
        assert scale > 0
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-11 * scale, err_msg=f"impulse group {j}")


# ``Solver(coefficients="float32")``: both kernels solve the problem whose coefficients are
# rounded to float32, in float64 arithmetic.
@pytest.mark.parametrize("case, changes", [("A", {}), ("B", {}), ("B", {"contact_stiffness": 5.0})])
@pytest.mark.parametrize("kernel", ["xla", "native"])
def test_float32_coefficients_solve_the_rounded_problem(case, changes, kernel):
    scene, model, params, posed = _posed(case, **changes)
    scene = scene.replace(solver=dataclasses.replace(scene.solver, max_iter=ITERATIONS, tol=0.0, kernel=kernel,
                                                     coefficients="float32"))
    solve = jax.jit(lambda *a: solve_contacts(*a[:3], scene, *a[3:], model.dt)[0])
    got = solve(model, posed.contacts, params, posed.v_free, posed.w_free, posed.inv_inertia, posed.start)
    want = reference_solve(scene, model, params, posed, "apgd", ITERATIONS, coefficients="float32")
    exact = reference_solve(scene, model, params, posed, "apgd", ITERATIONS)
    moved = 0.0
    for j, (g, w, e) in enumerate(zip(got, want, exact)):
        g = np.asarray(g).reshape(w.shape)
        scale = np.abs(w).max()
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-11 * scale, err_msg=f"impulse group {j}")
        moved = max(moved, np.abs(g - e).max() / scale)
    # The rounding moves the impulses by about float32's resolution, far above round-off.
    assert 1e-10 < moved < 1e-5, moved


def _closing_wall_rho(scene, model, params, posed):
    """``[w]`` the wall points' steps of ``Solver(wall_multiplicity="closing")`` from the dense
    rows: a point whose gap is within ``CLOSING_MARGIN`` theta dt of the larger of the loading
    speed and its free approach speed counts among its (cell, wall)'s closing points, and its
    step is the Jacobi step over (its largest row diagonal x their count); the others keep the
    documented step over (normal diagonal x all the cell's points on the wall)."""
    h, off = _rows(model, posed.contacts)[1]
    minv = _inverse_mass(model, posed.inv_inertia)
    v_free = np.concatenate([np.asarray(posed.v_free), np.asarray(posed.w_free)], axis=1).ravel()
    diag = np.einsum("mpr,rs,mps->mp", h, minv, h)
    approach = -(h[0] @ v_free + off[0])
    gap = np.asarray(posed.contacts.wall_gap)
    reach = CLOSING_MARGIN * scene.theta * float(model.dt) * np.maximum(float(params.velocity), approach)
    closing = (gap <= reach) & np.asarray(model.wall_mask)
    cell, wall = np.asarray(model.wall_cell), np.asarray(model.wall_index)
    step = float(model.jacobi_step)
    rho = np.empty(len(gap))
    for j in range(len(gap)):
        same = (cell == cell[j]) & (wall == wall[j]) & np.asarray(model.wall_mask)
        if closing[j]:
            rho[j] = step / (diag[:, j].max() * np.sum(same & closing))
        else:
            rho[j] = step / (diag[0, j] * np.sum(same))
    return rho, closing


@pytest.mark.parametrize("case, changes", [("A", {}), ("B", {}), ("A", {"wall_friction": False})])
@pytest.mark.parametrize("kernel", ["xla", "native"])
def test_closing_wall_multiplicity_steps_match_the_dense_reference(case, changes, kernel):
    scene, model, params, posed = _posed(case, **changes)
    scene = scene.replace(solver=dataclasses.replace(scene.solver, max_iter=ITERATIONS, tol=0.0, kernel=kernel,
                                                     wall_multiplicity="closing"))
    rho, closing = _closing_wall_rho(scene, model, params, posed)
    fewer = closing & (rho > np.asarray(posed.contacts.wall_rho) * (1 + 1e-9))
    assert np.any(fewer), "no wall point steps further than with all points: the test sees nothing"
    solve = jax.jit(lambda *a: solve_contacts(*a[:3], scene, *a[3:], model.dt)[0])
    got = solve(model, posed.contacts, params, posed.v_free, posed.w_free, posed.inv_inertia, posed.start)
    assert float(np.abs(np.asarray(got[1])[:, fewer]).max()) > 0, "no such point carries load"
    want = reference_solve(scene, model, params, dataclasses.replace(
        posed, contacts=dataclasses.replace(posed.contacts, wall_rho=rho)), "apgd", ITERATIONS)
    for j, (g, w) in enumerate(zip(got, want)):
        g = np.asarray(g).reshape(w.shape)
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-11 * np.abs(w).max(), err_msg=f"impulse group {j}")


def test_closing_wall_multiplicity_converges_to_the_same_solution_faster():
    # Frictionless cells and walls: a quadratic program, whose end-of-step velocities are unique.
    scene, model, params, posed = _posed("A", wall_friction=False)
    free = np.concatenate([np.asarray(posed.v_free), np.asarray(posed.w_free)], axis=1)
    out = {}
    for choice, iterations in (("all", 8000), ("closing", 8000), ("all", 1000), ("closing", 1000)):
        s = scene.replace(solver=dataclasses.replace(scene.solver, max_iter=iterations, tol=0.0,
                                                     wall_multiplicity=choice))
        _, v, w, _, _ = jax.jit(lambda *a: solve_contacts(*a[:3], s, *a[3:], model.dt))(
            model, posed.contacts, params, posed.v_free, posed.w_free, posed.inv_inertia, posed.start)
        out[choice, iterations] = np.concatenate([np.asarray(v), np.asarray(w)], axis=1)
    solution = out["all", 8000]
    change = np.linalg.norm(solution - free)
    assert change > 0
    error = {key: np.linalg.norm(v - solution) / change for key, v in out.items()}
    assert error["closing", 8000] < 1e-9, error
    assert error["closing", 1000] < 0.1 * error["all", 1000], error
