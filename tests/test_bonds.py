"""Cohesive bonds against analytic references: a two-cell bond, objectivity, and the uniaxial
patch test of a rigid-body-spring network (elastic uniformity: E = k*, nu = 0 for k_t = k_n)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jaxcrush as jc
from jaxcrush.dynamics import rotation as rot
from jaxcrush.dynamics.bonds import bond_geometry, bond_update, dashpot_eta, elastic_energy, stretch_at
from jaxcrush.dynamics.contacts import contact_geometry
from jaxcrush.dynamics.scan import kinetic_energy
from jaxcrush.model.prepare import prepare
from jaxcrush.dynamics.state import SHEAR_S, SHEAR_T, TENSION, initial_state
from jaxcrush.dynamics.step import step

FREE = jc.Scene(walls=(), wall_friction=False)


def free_params(**kw):
    return jc.Params(mu_walls=0.0, **kw)


@pytest.fixture(scope="module")
def pair():
    # Two unit-area box cells; seeds at the centroids, l0 = 0.5, S = 1, k = k* S / l0 = 2 k*.
    return jc.tessellate(np.array([[0.25, 0.5, 0.5], [0.75, 0.5, 0.5]]), jc.Box())


def forces(model, params, scene, state, u, q, v=None, w=None):
    n = model.mass.shape[0]
    v = jnp.zeros((n, 3)) if v is None else v
    w = jnp.zeros((n, 3)) if w is None else w
    geo = bond_geometry(model, u, q)
    return bond_update(model, params, scene, state, geo, q, v, w)


@pytest.mark.parametrize("mode", ["points", "energy"])
@pytest.mark.parametrize("axis, brk", [(0, TENSION), (1, SHEAR_T), (2, SHEAR_S)])
def test_two_cell_bond_force_and_exact_break(pair, mode, axis, brk):
    scene = FREE.replace(bond_forces=mode)
    params = free_params(k_n=1.3, k_t=0.7, sigma_n=4e-3, sigma_t=6e-3)
    model, params, _ = prepare(pair, scene, params)
    state = initial_state(model, scene)
    direction = np.asarray(model.bond_frame[0, axis])
    k_star = [1.3, 0.7, 0.7][axis]
    d_max = 0.5 * [4e-3, 6e-3, 6e-3][axis] / k_star
    q0 = state.rotation
    for delta, broken in ((0.3 * d_max, False), (d_max * (1 - 1e-9), False), (d_max * (1 + 1e-9), True)):
        u = jnp.zeros((2, 3)).at[1].set(delta * direction)
        force, torque, intact, now, mode_now, _, released, _ = forces(model, params, scene, state, u, q0)
        assert bool(now[0]) == broken
        if broken:
            assert int(mode_now[0]) == brk
            assert float(released) == pytest.approx(0.5 * 2 * k_star * delta**2, rel=1e-12)
            np.testing.assert_array_equal(force, 0.0)
        else:
            np.testing.assert_allclose(force[1], -2 * k_star * delta * direction, rtol=1e-12, atol=1e-18)
            np.testing.assert_allclose(force[0], -force[1], rtol=1e-12)
            # "energy": the frame turns with the pair, so shear also loads its rotation,
            # -k Delta (l0 / 2) (e x n0) on each cell; "points": forces at the seeds only.
            expect = 0.0
            if mode == "energy":
                expect = -2 * k_star * delta * 0.25 * np.cross(direction, np.asarray(model.bond_frame[0, 0]))
            np.testing.assert_allclose(torque, np.broadcast_to(expect, (2, 3)), atol=1e-14 * delta)
    # Broken is for good: back at zero stretch, a broken bond stays broken.
    state = state.replace(bond_intact=jnp.zeros(1, bool))
    force = forces(model, params, scene, state, jnp.zeros((2, 3)), q0)[0]
    np.testing.assert_array_equal(force, 0.0)


@pytest.mark.parametrize("axis, brk", [(0, TENSION), (1, SHEAR_T)])
def test_two_cell_smooth_damage_law(pair, axis, brk):
    # F = (1 - D(r)) k Delta with r = k* Delta / (l0 sigma), D the smoothstep over r in
    # [1 - w/2, 1 + w/2]; irreversible (D keeps its largest value); broken once D = 1.
    scene = FREE.replace(bond_breakage="smooth")
    params = free_params(k_n=1.3, k_t=0.7, sigma_n=4e-3, sigma_t=6e-3, break_width=0.2)
    model, params, _ = prepare(pair, scene, params)
    state = initial_state(model, scene)
    direction = np.asarray(model.bond_frame[0, axis])
    k_star, sigma = [1.3, 0.7][axis], [4e-3, 6e-3][axis]
    d_max = 0.5 * sigma / k_star
    for r in (0.5, 0.95, 1.0, 1.05, 0.8, 1.1):
        u = jnp.zeros((2, 3)).at[1].set(r * d_max * direction)
        force, _, intact, now, mode_now, _, _, damage = forces(model, params, scene, state, u,
                                                                      state.rotation)
        t = np.clip((max(r, 0) - 1) / 0.2 + 0.5, 0, 1)
        expect = max(float(state.bond_damage[0]), t * t * (3 - 2 * t))
        assert float(damage[0]) == pytest.approx(expect, abs=1e-12)
        if expect < 1:
            np.testing.assert_allclose(force[1], -(1 - expect) * 2 * k_star * r * d_max * direction, rtol=1e-10)
            assert bool(intact[0])
        else:
            assert bool(now[0]) and int(mode_now[0]) == brk
            np.testing.assert_array_equal(force, 0.0)
        state = state.replace(bond_damage=damage, bond_intact=intact)
    assert float(state.bond_damage[0]) == 1.0 and not bool(state.bond_intact[0])


def oscillate(pair, damping, xi, dt_periods=None, dt_over_limit=None, steps=2400, **scene_terms):
    """A free normal oscillation of the two-cell bond (no contacts): ``(x [steps], energy
    [steps], model, info)`` with energy = kinetic + elastic + dissipated; ``dt_over_limit`` is
    in units of the springs' explicit limit."""
    scene = FREE.replace(bond_tangential=False, bond_damping=damping, **scene_terms)
    params = free_params(k_t=0.0, damping=xi, sigma_n=10.0)
    model, params, info = prepare(pair, scene, params)
    omega = np.sqrt(2.0 / float(model.bond_mred[0]))  # k = 2, m_red = m / 2
    dt = 2 * np.pi / omega / dt_periods if dt_periods else dt_over_limit * info["dt_explicit"]
    # The bond alone: no contact points, so an implicit dashpot is a single row of the solve,
    # lambda_max(D^-1 (W + C)) = 1 exactly.
    model = model.replace(face_mask=jnp.zeros_like(model.face_mask), dt=jnp.asarray(dt),
                          jacobi_step=jnp.asarray(1.0))
    state = initial_state(model, scene)
    state = state.replace(displacement=jnp.array([[-1e-3, 0, 0], [1e-3, 0, 0]]))

    def body(c, _):
        c = step(scene, model, params, c)[0]
        rec = _record_energy(scene, model, params, c)
        return c, (c.displacement[1, 0], rec)

    x, energy = jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps)[1])(state)
    return np.asarray(x), np.asarray(energy), model, info, omega


def _record_energy(scene, model, params, state):
    stretch = stretch_at(model, state.displacement, state.rotation, 1)
    return (kinetic_energy(model, state) + elastic_energy(model, params, stretch, state.bond_intact, 1)
            + state.dissipated)


@pytest.mark.parametrize("damping", ["explicit", "implicit"])
def test_free_oscillation_has_the_damping_ratio(pair, damping):
    xi = 0.1
    x, energy, model, _, omega = oscillate(pair, damping, xi, dt_periods=400)
    peaks = np.flatnonzero((x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:])) + 1
    ratios = np.log(x[peaks[:-1]] / x[peaks[1:]])
    measured = ratios / np.sqrt(4 * np.pi**2 + ratios**2)
    np.testing.assert_allclose(measured, xi, rtol=0.02)
    period = np.diff(peaks).mean() * float(model.dt)
    assert period == pytest.approx(2 * np.pi / (omega * np.sqrt(1 - xi**2)), rel=0.01)
    if damping == "implicit":
        # The dashpot impulses are booked as -Q.(U + U+)/2, the kinetic energy change they
        # cause: what remains is the springs' symplectic-Euler energy error, bounded by about
        # omega dt / 2 while the bond oscillates, and gone once it has come to rest (the
        # dissipated energy is then all of the initial energy).
        e0 = 0.5 * 2.0 * (2e-3) ** 2
        omega_dt = omega * float(model.dt)
        np.testing.assert_allclose(energy, e0, rtol=omega_dt)
        assert energy[-1] == pytest.approx(e0, rel=1e-4)


@pytest.mark.parametrize("damping", ["explicit", "implicit"])
def test_stability_limit_of_one_bond(pair, damping):
    # One normal mode, omega^2 = k / m_red, damping c = eta / m_red = 2 xi omega: explicit
    # dashpots bound dt by 4 / (c + sqrt(c^2 + 4 omega^2)), implicit ones by 2 / omega.
    xi = 1.0
    _, _, model, info, omega = oscillate(pair, damping, xi, dt_periods=400, steps=1)
    c = 2 * xi * omega
    expect = 2 / omega if damping == "implicit" else 4 / (c + np.sqrt(c * c + 4 * omega**2))
    assert info["dt_limit"] == pytest.approx(expect, rel=1e-3)
    # Below the limit the oscillation decays, above it (undamped springs for implicit) it grows.
    below = oscillate(pair, damping, xi, dt_over_limit=0.98, steps=400)[0]
    assert np.all(np.isfinite(below)) and abs(below[-1]) < 1e-3
    above = oscillate(pair, damping, 0.0 if damping == "implicit" else xi, dt_over_limit=1.05, steps=400)[0]
    assert not (abs(above[-1]) < 1e-3)


@pytest.mark.parametrize("theta", [1.0, 0.5])
@pytest.mark.parametrize("xi", [0.0, 0.3])
def test_implicit_springs_are_the_linearly_implicit_step(pair, theta, xi):
    """With implicit springs the bond's relative motion x (stretch) follows, at 5x the
    springs' explicit limit (omega dt = 10), the recurrence x_m = x + (1 - theta) dt v,
    v+ = (v - dt omega^2 x_m) / (1 + c dt + theta omega^2 dt^2), x+ = x_m + theta dt v+
    (c = 2 xi omega: the end-of-step spring force linearised about x_m, with the implicit
    dashpot): stable, and at theta = 1 backward Euler, whose energy never grows."""
    steps = 40
    x, energy, model, info, omega = oscillate(pair, "implicit", xi, dt_over_limit=5.0, steps=steps,
                                              theta=theta, bond_springs="implicit")
    dt, c = float(model.dt), 2 * xi * omega
    assert omega * dt == pytest.approx(10.0, rel=1e-3)
    rel, v, expect = 2e-3, 0.0, []  # the helper's start: cell q at +1e-3, p at -1e-3
    for _ in range(steps):
        mid = rel + (1 - theta) * dt * v
        v = (v - dt * omega**2 * mid) / (1 + c * dt + theta * (omega * dt) ** 2)
        rel = mid + theta * dt * v
        expect.append(rel / 2)
    np.testing.assert_allclose(x, expect, rtol=1e-7, atol=1e-12 * 2e-3)
    assert np.max(np.abs(x[steps // 2:])) < 0.5e-3  # decays from 1e-3
    if theta == 1.0:
        assert np.all(np.diff(energy) <= 1e-12 * energy[0])
    if xi == 0.0:
        # Only the dashpots' share of the rows' impulse is booked as dissipation: none here,
        # so the energy falls by backward Euler's numerical damping alone.
        e0 = 0.5 * 2.0 * (2e-3) ** 2
        elastic = 0.5 * 2.0 * (2 * x[:5]) ** 2  # while far above round-off
        assert np.all(energy <= e0 * (1 + 1e-9)) and np.all(energy[:5] >= elastic * (1 - 1e-9))
        assert energy[-1] < 0.5 * e0


@pytest.mark.parametrize("mode", ["points", "energy"])
def test_rigid_motion_creates_no_bond_force(mode):
    tess = jc.tessellate_cylinder(60, seed=4)
    scene = jc.Scene.diametral("A", bond_forces=mode)
    model, params, _ = prepare(tess, scene)
    state = initial_state(model, scene)
    r = Rotation.from_rotvec([0.3, -0.5, 0.2])
    x0 = tess.centroid
    u = jnp.asarray(r.apply(x0) - x0 + np.array([0.1, -0.2, 0.05]))
    xyzw = r.as_quat()
    q = jnp.tile(jnp.asarray([xyzw[3], *xyzw[:3]]), (60, 1))
    stretch = stretch_at(model, u, q, 3)
    assert np.abs(stretch).max() < 1e-15
    force, torque = forces(model, params, scene, state, u, q)[:2]
    assert np.abs(force).max() < 1e-15 and np.abs(torque).max() < 1e-16
    if mode == "energy":
        # The stretch rates are objective too: a rigid spin loads no dashpot.
        spin = jnp.asarray([0.2, 0.1, -0.3])
        v = jnp.cross(spin, jnp.asarray(x0) + u) + jnp.asarray([0.01, 0.0, 0.0])
        w = jnp.tile(spin, (60, 1))
        force, torque = forces(model, params, scene, state, u, q, v, w)[:2]
        assert np.abs(force).max() < 1e-15 and np.abs(torque).max() < 1e-15


@pytest.mark.parametrize("damping", ["explicit", "implicit"])
def test_energy_form_forces_are_minus_the_energy_gradient(damping):
    """The energy form's closed-form forces and torques equal minus the gradient of 0.5 sum
    (k Delta^2 + dashpot) by automatic differentiation of ``stretch_at`` in the displacements and
    world-frame spins, and its explicit dashpots' rates the stretch's derivative along the motion
    (jvp), at a configuration whose cells turn apart by up to ~0.3 rad (the mean rotation's rate
    weights far from 1/2)."""
    tess = jc.tessellate_cylinder(30, seed=2)
    scene = jc.Scene(walls=(), wall_friction=False, bond_forces="energy", bond_damping=damping)
    params = free_params(sigma_n=1e3, sigma_t=1e3, damping=0.3)
    model, params, state = jc.init(tess, scene, params)
    rng = np.random.default_rng(3)
    n = tess.n_cells
    turn = Rotation.from_rotvec([0.4, -0.2, 0.7]) * Rotation.from_rotvec(0.15 * rng.standard_normal((n, 3)))
    q = jnp.asarray(np.roll(turn.as_quat(), 1, axis=1))  # scalar first
    u = jnp.asarray(1e-2 * rng.standard_normal((n, 3)))
    v, w = jnp.asarray(rng.standard_normal((n, 3))), jnp.asarray(rng.standard_normal((n, 3)))
    force, torque = forces(model, params, scene, state, u, q, v, w)[:2]

    def stretch(du, spin):
        return stretch_at(model, u + du, rot.integrate(q, spin, 1.0), 3)

    zero = jnp.zeros((n, 3))
    rate = jax.jvp(stretch, (zero, zero), (v, w))[1]
    k = np.outer(np.asarray(model.bond_area / model.bond_length), [params.k_n, params.k_t, params.k_t])
    tension = k * np.asarray(stretch(zero, zero))
    if damping == "explicit":
        tension = tension + np.asarray(dashpot_eta(model, params, 3)) * np.asarray(rate)
    grad_u, grad_spin = jax.grad(lambda du, spin: jnp.sum(jnp.asarray(tension) * stretch(du, spin)), (0, 1))(zero, zero)
    scale = float(jnp.max(jnp.abs(grad_u)))
    np.testing.assert_allclose(force, -grad_u, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(torque, -grad_spin, rtol=0, atol=1e-12 * scale)
    # Not trivially zero: the torques carry the frame's turn (about the grad's size).
    assert float(jnp.max(jnp.abs(grad_spin))) > 1e-2 * scale


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["points", "energy"])
def test_uniaxial_tension_patch_test(mode):
    """k_t = k_n: the tangent stiffness of the bonds, solved with the two end slabs pulled
    apart, gives E = k* and nu = 0 (elastic uniformity: the affine field is the solution).

    The rotations are held: in the paper's model (forces at the seeds) turning the cells about
    their seeds turns the bond frames at no cost and unloads the bonds; only the face
    contacts stop it (docs/model.md section 6). The affine solution opens every face point, so it
    is an equilibrium of the full model with idle contacts."""
    dom = jc.Box([0, 0, 0], [2.0, 1.0, 1.0])
    tess = jc.tessellate(jc.random_seeds(dom, 300, seed=6, min_distance=0.08), dom)
    scene = jc.Scene(walls=(), wall_friction=False, bond_forces=mode)
    params = free_params(k_n=1.0, k_t=1.0, sigma_n=1e3, sigma_t=1e3)
    model, params, _ = prepare(tess, scene, params)
    state = initial_state(model, scene)
    n = tess.n_cells
    q_id = state.rotation

    def generalized_force(x):
        u, spin = x[: 3 * n].reshape(n, 3), x[3 * n:].reshape(n, 3)
        f, t = forces(model, params, scene, state, u, rot.integrate(q_id, spin, 1.0))[:2]
        return jnp.concatenate([f.ravel(), t.ravel()])

    stiffness = -np.asarray(jax.jacfwd(generalized_force)(jnp.zeros(6 * n)))
    eps = 1e-4
    seed_x = tess.seeds[:, 0]
    left, right = seed_x < 0.2, seed_x > 1.8
    fixed = np.zeros(6 * n, bool)
    fixed[3 * np.flatnonzero(left | right)] = True  # x displacement of the slab cells
    fixed[3 * n:] = True  # rotations held
    value = np.zeros(6 * n)
    value[3 * np.arange(n)] = eps * seed_x  # prescribed: the seeds' affine displacement
    free = ~fixed
    rhs = -stiffness[np.ix_(free, fixed)] @ value[fixed]
    sol = value.copy()
    # lstsq: lateral rigid translations are free (singular, consistent system).
    sol[free] = np.linalg.lstsq(stiffness[np.ix_(free, free)], rhs, rcond=None)[0]
    reaction = (stiffness @ sol)[: 3 * n].reshape(n, 3)
    young = reaction[right, 0].sum() / 1.0 / eps  # cross-section 1 x 1
    assert young == pytest.approx(1.0, rel=0.01), young
    u = sol[: 3 * n].reshape(n, 3)
    inner = ~(left | right)
    for axis in (1, 2):
        nu = -np.polyfit(tess.seeds[inner, axis], u[inner, axis], 1)[0] / eps
        assert abs(nu) < 0.02, nu
    # In tension no face closes: away from the ends (where the end facets make the field
    # non-affine) every face point opens, so the contacts stay idle.
    u_dev = jnp.asarray(u)
    con = contact_geometry(model, params, scene, u_dev, q_id, bond_geometry(model, u_dev, q_id)[0],
                           0.0, model.inv_inertia)
    middle = (seed_x > 0.5) & (seed_x < 1.5)
    between_inner = middle[tess.face_cells].all(axis=1)
    gaps = np.where(np.asarray(con.face_mask), np.asarray(con.face_gap), np.inf)[between_inner]
    assert gaps.min() > -1e-12


@pytest.mark.parametrize("forces_", ["points", "energy"])
def test_implicit_dashpot_rows_are_the_stretch_rates(forces_):
    """The implicit dashpots' rows, applied to cell velocities, give the bonds' stretch rates:
    for "points" the relative velocity of the seeds along the frame, for "energy" the exact
    rate dDelta/dt of ``stretch_at`` (which adds the frame's turn with the pair's mean
    rotation), here from its derivative along the motion (jvp)."""
    from jaxcrush.dynamics.contacts import relative_velocities
    from jaxcrush.dynamics.step import pose

    tess = jc.tessellate_cylinder(30, seed=4)
    scene = jc.Scene(walls=(), wall_friction=False, bond_forces=forces_, bond_damping="implicit")
    model, params, state = jc.init(tess, scene, free_params())
    rng = np.random.default_rng(0)
    n = tess.n_cells
    turn = Rotation.from_rotvec([0.0, 0.0, 0.3]) * Rotation.from_rotvec(1e-4 * rng.standard_normal((n, 3)))
    quat = jnp.asarray(np.roll(turn.as_quat(), 1, axis=1))  # scalar first
    state = state.replace(displacement=jnp.asarray(1e-3 * rng.standard_normal((n, 3))), rotation=quat)
    v, w = jnp.asarray(rng.standard_normal((n, 3))), jnp.asarray(rng.standard_normal((n, 3)))
    # theta = 1: the problem is posed at the state's own configuration.
    posed = pose(scene, model, params, state)
    rows = relative_velocities(model, posed.contacts, jnp.concatenate([v, w], axis=1))[2]  # [3, b]

    def stretch(h):
        return stretch_at(model, state.displacement + h * v, rot.integrate(state.rotation, w, h), 3)

    _, rate = jax.jvp(stretch, (0.0,), (1.0,))
    if forces_ == "energy":
        np.testing.assert_allclose(rows.T, rate, rtol=1e-3, atol=1e-3 * float(jnp.max(jnp.abs(rate))))
    else:
        # The seeds' relative velocity misses the frame's turn: the rows differ from the rates.
        assert float(jnp.max(jnp.abs(rows.T - rate))) > 1e-2 * float(jnp.max(jnp.abs(rate)))


def test_energy_bonds_with_implicit_dashpots_conserve_energy():
    """With the bond forces from the energy and implicit dashpots, work = kinetic + elastic +
    dissipated (the dashpot and contact losses counted from the solve) at every record,
    through the peak and the first breaks (the "points" forces do not: RESULTS.md)."""
    tess = jc.tessellate_cylinder(40, seed=0)
    res = jc.simulate(tess, jc.Scene.diametral("A", bond_forces="energy", bond_damping="implicit"),
                      max_displacement=3e-3, progress=False)
    assert res.broken_count[-1].sum() > 0
    created = res.kinetic_energy + res.elastic_energy + res.dissipated_energy - res.work
    assert np.all(np.abs(created) <= 0.03 * res.work.max())
