"""The contact solver against hand-computed mechanics: a block on an inclined plane (stick and
slip with Coulomb friction), a stack under gravity, and the convergence of the residual."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush.model.prepare import prepare
from jaxcrush.dynamics.state import initial_state
from jaxcrush.dynamics.step import step

SOLVER = jc.Solver(max_iter=300, tol=1e-12, method="apgd")


def run_steps(scene, model, params, state, n):
    def body(s, _):
        s, info = step(scene, model, params, s)
        return s, info

    return jax.jit(lambda s: jax.lax.scan(body, s, None, length=n))(state)


@pytest.mark.parametrize("angle_deg, slips", [(10.0, False), (30.0, True)])
def test_block_on_an_inclined_plane(angle_deg, slips):
    # Two bonded box cells on a floor (normal +y); gravity tilted by the slope angle.
    dom = jc.Box([0, 0, 0], [0.4, 0.1, 0.2])
    tess = jc.tessellate(np.array([[0.1, 0.05, 0.1], [0.3, 0.05, 0.1]]), dom)
    mu, g = 0.3, 1.0
    th = np.radians(angle_deg)
    floor = jc.Wall("floor", (0.0, 1.0, 0.0))
    scene = jc.Scene(walls=(floor,), wall_window=0.01, solver=SOLVER,
                     gravity=(g * np.sin(th), -g * np.cos(th), 0.0))
    params = jc.Params(mu_walls=mu, sigma_n=1e3, sigma_t=1e3)
    # A fixed dt well below the stability limit of these two cells (1.2 with explicit
    # dashpots, 2.8 with implicit ones), so that one time unit takes 20 steps either way.
    model, params, _ = prepare(tess, scene, params, dt=0.05)
    assert model.wall_cell.shape[0] == 8  # 4 bottom corners of each cell
    state = initial_state(model, scene)
    n = 20
    state, info = run_steps(scene, model, params, state, n)
    t = n * float(model.dt)
    v = np.asarray(state.velocity)
    if slips:
        expect = g * (np.sin(th) - mu * np.cos(th))
        np.testing.assert_allclose(v[:, 0] / t, expect, rtol=5e-3)
        # Sliding friction is mu times the normal force.
        imp = np.asarray(info.wall_impulse).sum(axis=0)[0]
        assert -imp[0] / imp[1] == pytest.approx(mu, rel=1e-3)
    else:
        assert np.abs(v).max() < 1e-8
    assert np.abs(v[:, 1]).max() < 1e-8  # it stays on the plane
    assert float(np.max(np.asarray(info.penetration))) < 1e-10


def test_stack_under_gravity_carries_the_weight_above():
    # Three frictionless box cells stacked on a floor, with negligible bonds: each face carries
    # the weight of the cells above it, the floor the whole weight.
    dom = jc.Box([0, 0, 0], [0.1, 0.3, 0.1])
    tess = jc.tessellate(np.array([[0.05, 0.05, 0.05], [0.05, 0.15, 0.05], [0.05, 0.25, 0.05]]), dom)
    floor = jc.Wall("floor", (0.0, 1.0, 0.0))
    scene = jc.Scene(walls=(floor,), wall_window=0.01, wall_friction=False, solver=SOLVER,
                     bond_tangential=False, gravity=(0.0, -1.0, 0.0))
    params = jc.Params(k_n=1e-9, k_t=0.0, mu_walls=0.0, sigma_n=1e3)
    model, params, _ = prepare(tess, scene, params, dt=1e-3)
    state = initial_state(model, scene)
    state, info = run_steps(scene, model, params, state, 50)
    dt = float(model.dt)
    weight = 1.0 / 3.0  # the grain's mass is 1
    np.testing.assert_allclose(np.asarray(info.wall_impulse)[-1, 0], [0.0, 3 * weight * dt, 0.0], atol=1e-15)
    face = np.asarray(state.face_impulse)[0].sum(axis=1)  # per face, summed over its points
    order = np.argsort(tess.face_centroid[:, 1])
    np.testing.assert_allclose(face[order], [2 * weight * dt, weight * dt], rtol=1e-9)
    np.testing.assert_allclose(np.asarray(state.velocity), 0.0, atol=1e-12)


@pytest.mark.slow
def test_residual_converges():
    # The grain falling onto the bottom wall at 1e-4: the relative impulse change falls
    # about as 1/K (docs/model.md section 6: a poor stopping test) and the overlap at the end of
    # the step with it.
    tess = jc.tessellate_cylinder(120, seed=3)
    base = jc.Scene.diametral("B")
    residuals, overlaps = [], []
    for k in (10, 100, 1000):
        scene = base.replace(solver=jc.Solver(max_iter=k, tol=0.0, method="apgd"))
        model, params, _ = prepare(tess, scene)
        state = initial_state(model, scene)
        state = state.replace(velocity=state.velocity.at[:, 1].set(-1e-4))
        _, info = jax.jit(lambda s: step(scene, model, params, s))(state)
        residuals.append(float(info.residual))
        overlaps.append(float(info.penetration))
    assert residuals[0] > 5 * residuals[1] > 25 * residuals[2]
    assert overlaps[2] < 0.5 * overlaps[0]


def _impact_velocities(case, solver):
    """Cell velocities and angular velocities ``[6 n]`` (flattened) after one step of the grain
    falling onto the bottom wall at 1e-4 from a cold start: the whole contact network at once,
    ill-conditioned. (The velocities are compared, not the impulses: with several points per
    face the rigid network is redundant and its impulses are not unique.)"""
    tess = jc.tessellate_cylinder(120, seed=3)
    # The contact network alone: explicit dashpots (case A's default, implicit ones, adds
    # their unconstrained rows to the solve).
    scene = jc.Scene.diametral(case, bond_damping="explicit", solver=solver)
    model, params, _ = prepare(tess, scene)
    state = initial_state(model, scene)
    state = state.replace(velocity=state.velocity.at[:, 1].set(-1e-4))
    state, _ = jax.jit(lambda s: step(scene, model, params, s))(state)
    return np.concatenate([np.ravel(state.velocity), np.ravel(state.angular_velocity)])


@pytest.mark.slow
@pytest.mark.parametrize("case, agree, gain", [("A", 1e-3, 0.1), ("B", 0.05, 0.8)])
def test_chebyshev_acceleration_converges_to_the_same_solution_faster_than_jacobi(case, agree, gain):
    # The same solution as APGD after 20000 iterations (frictionless: APGD itself moves by
    # 1.4e-4 from 20000 to 40000 iterations; with friction, De Saxce's problem is not monotone
    # and both converge slowly: APGD moves by 4e-3), reached in fewer iterations than plain
    # projected Jacobi (relaxation 1 for both: only the acceleration differs). Measured:
    # after 1000 iterations Chebyshev is 0.019 (A) and 0.55 (B) off, Jacobi 0.78 and 0.84.
    ref = _impact_velocities(case, jc.Solver(max_iter=20000, method="apgd"))
    cheb = _impact_velocities(case, jc.Solver(max_iter=20000, method="chebyshev", spectral_radius=0.99999))
    assert np.linalg.norm(cheb - ref) < agree * np.linalg.norm(ref)

    def error(method, k):
        x = _impact_velocities(case, jc.Solver(max_iter=k, method=method, relaxation=1.0))
        return np.linalg.norm(x - ref) / np.linalg.norm(ref)

    assert error("chebyshev", 1000) < gain * error("jacobi", 1000)


def test_compliant_stack_settles_on_the_spring_overlaps():
    # The stack again, bonds broken, with compliant face contacts of stiffness
    # K = kappa k_n* S / l0 per face: at rest each face is compressed by the weight above it
    # over K (the floor stays rigid).
    dom = jc.Box([0, 0, 0], [0.1, 0.3, 0.1])
    tess = jc.tessellate(np.array([[0.05, 0.05, 0.05], [0.05, 0.15, 0.05], [0.05, 0.25, 0.05]]), dom)
    kappa = 1e4
    scene = jc.Scene(walls=(jc.Wall("floor", (0.0, 1.0, 0.0)),), wall_window=0.01, wall_friction=False,
                     solver=SOLVER, bond_tangential=False, gravity=(0.0, -1.0, 0.0), contact_stiffness=kappa)
    params = jc.Params(k_n=1.0, k_t=0.0, mu_walls=0.0, sigma_n=1e3)
    model, params, _ = prepare(tess, scene, params, dt=1e-3)
    state = initial_state(model, scene)
    state = state.replace(bond_intact=jnp.zeros_like(state.bond_intact))
    state, _ = run_steps(scene, model, params, state, 4000)
    k_face = kappa * 1.0 * 0.01 / 0.1
    weight = 1.0 / 3.0
    y = np.asarray(state.displacement)[:, 1]
    order = np.argsort(tess.centroid[:, 1])
    np.testing.assert_allclose(y[order], [0.0, -2 * weight / k_face, -3 * weight / k_face],
                               rtol=1e-3, atol=1e-9)
    # Nearly at rest: the contact springs' oscillation (speed ~ omega x overlap ~ 3e-2 at
    # the start) has decayed through the implicit step's numerical damping.
    np.testing.assert_allclose(np.asarray(state.velocity), 0.0, atol=1e-6)


@pytest.mark.slow
def test_stiff_compliant_contacts_recover_the_rigid_model():
    tess = jc.tessellate_cylinder(120, seed=3)
    forces = {}
    for kappa in (None, 1e9, 1e2):
        res = jc.simulate(tess, jc.Scene.diametral("A", contact_stiffness=kappa), max_displacement=2e-4,
                          progress=False)
        forces[kappa] = res.wall_normal_force[-1, 0]
    assert forces[1e9] == pytest.approx(forces[None], rel=2e-3)
    assert forces[1e2] < 0.9 * forces[None]  # softer contacts, a softer grain


@pytest.mark.parametrize("case", ["A", "B"])
def test_face_rows_are_the_gap_rates(case):
    """The face points' normal rows, applied to cell velocities, give the rate of the gap that
    ``contact_geometry`` measures, to round-off, here from its derivative along the motion (jvp),
    in a configuration where the cells have turned apart (0.5 rad) and moved apart (1e-2 d), as
    a loose cell does after its bonds broke: the gap turns with the frame (the pair's mean
    rotation) and the rows must see it exactly, or the overlap corrections feed energy in."""
    from scipy.spatial.transform import Rotation

    from jaxcrush.dynamics import rotation as rot
    from jaxcrush.dynamics.bonds import bond_geometry
    from jaxcrush.dynamics.contacts import contact_geometry, relative_velocities

    tess = jc.tessellate_cylinder(30, seed=4)
    scene = jc.Scene.diametral(case)
    model, params, _ = jc.init(tess, scene)
    rng = np.random.default_rng(1)
    n = tess.n_cells
    turn = Rotation.from_rotvec(0.5 * rng.standard_normal((n, 3)) / np.sqrt(3))
    quat = jnp.asarray(np.roll(turn.as_quat(), 1, axis=1))  # scalar first
    disp = jnp.asarray(1e-2 * rng.standard_normal((n, 3)))
    v, w = jnp.asarray(rng.standard_normal((n, 3))), jnp.asarray(rng.standard_normal((n, 3)))

    def contacts_at(h):
        # inv_inertia only scales the solver's steps, not the rows or the gaps.
        u, q = disp + h * v, rot.integrate(quat, w, h)
        return contact_geometry(model, params, scene, u, q, bond_geometry(model, u, q)[0], 0.0, model.inv_inertia)

    rows = relative_velocities(model, contacts_at(0.0), jnp.concatenate([v, w], axis=1))[0][0]  # [b, k]

    def gap(h):
        return contacts_at(h).face_gap

    _, rate = jax.jvp(gap, (0.0,), (1.0,))
    mask = np.asarray(model.face_mask)
    rows, rate = np.asarray(rows)[mask], np.asarray(rate)[mask]
    np.testing.assert_allclose(rows, rate, rtol=1e-9, atol=1e-12)


def test_the_member_scatter_equals_each_members_scatter_and_its_derivatives():
    # vmapped over members with one shared index (an alpha sweep), the reduction onto the cells
    # runs as one scatter of member-offset rows: each member's sum must be its own scatter, and
    # forward and reverse derivatives those of the plain scatter.
    from jaxcrush.dynamics import vec

    rng = np.random.default_rng(0)
    n, m, members = 7, 40, 3
    index = jnp.asarray(rng.integers(0, n, m))
    values = jnp.asarray(rng.normal(size=(members, m, 6)))
    plain = lambda v, i: jnp.zeros((n, 6)).at[i].add(v)  # noqa: E731
    want = np.stack([plain(v, index) for v in values])
    np.testing.assert_allclose(jax.vmap(lambda v: vec.scatter_add(v, index, n))(values), want, rtol=1e-14)
    # members with their own indices, and an unbatched value with batched indices
    indices = jnp.asarray(rng.integers(0, n, (members, m)))
    np.testing.assert_allclose(jax.vmap(lambda v, i: vec.scatter_add(v, i, n))(values, indices),
                               np.stack([plain(v, i) for v, i in zip(values, indices)]), rtol=1e-14)
    np.testing.assert_allclose(jax.vmap(lambda i: vec.scatter_add(values[0], i, n))(indices),
                               np.stack([plain(values[0], i) for i in indices]), rtol=1e-14)
    # derivatives, vmapped: a nonlinear function of the sums
    weights = jnp.asarray(rng.normal(size=(n, 6)))
    f = lambda v: jnp.sum(weights * jnp.sin(vec.scatter_add(v, index, n)))  # noqa: E731
    g = lambda v: jnp.sum(weights * jnp.sin(plain(v, index)))  # noqa: E731
    np.testing.assert_allclose(jax.vmap(jax.grad(f))(values), jax.vmap(jax.grad(g))(values), rtol=1e-13)
    tangent = jnp.ones_like(values)
    np.testing.assert_allclose(jax.vmap(lambda v, t: jax.jvp(f, (v,), (t,))[1])(values, tangent),
                               jax.vmap(lambda v, t: jax.jvp(g, (v,), (t,))[1])(values, tangent), rtol=1e-13)
