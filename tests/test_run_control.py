"""Run control: dt refused above the stability limit, divergence stops a run cleanly, the
stop criteria, float32."""

import numpy as np
import pytest

import jaxcrush as jc


@pytest.fixture(scope="module")
def tess():
    return jc.tessellate_cylinder(60, seed=7)


def test_dt_above_the_limit_is_refused_with_the_limit_named(tess):
    res = jc.simulate(tess, jc.Scene.diametral("A"), max_displacement=1e-4, progress=False)
    with pytest.raises(ValueError, match=r"dt=.* is above the explicit stability limit .* \(by a factor 2\)"):
        jc.simulate(tess, jc.Scene.diametral("A"), dt=2.0 * res.dt_limit, progress=False)


@pytest.mark.slow
def test_divergence_stops_the_run_and_keeps_the_records(tess):
    # Unbreakable bonds at 3x the stability limit: the explicit bond update blows up (with
    # case A's default implicit dashpots, critically damped at the end-of-step velocities,
    # 3x the springs' limit still runs).
    scene = jc.Scene.diametral("A", bond_damping="explicit")
    limit = jc.simulate(tess, scene, max_displacement=1e-4, progress=False).dt_limit
    with pytest.warns(UserWarning, match=r"is 3x the explicit stability limit .* may be wrong"):
        res = jc.simulate(tess, scene, jc.Params(sigma_n=1e6, sigma_t=1e6), dt=3 * limit,
                          force_dt=True, max_displacement=1e-2, stop_after_peak=None, records_per_chunk=4,
                          progress=False)
    # The energy watch of a forced step or the non-finite check, whichever comes first.
    assert res.status.startswith("diverged: ")
    assert len(res.time) >= 1  # what was recorded until then comes back
    step = int(res.status.split(" step ")[1].split()[0])
    assert 0 <= step <= res.steps


def test_a_forced_unstable_step_stops_when_it_creates_kinetic_energy(tess):
    """Breakable bonds at 3x the limit (explicit dashpots) never produce a non-finite number:
    the unstable bonds break instead, and the run would end normally, wrong. The energy watch
    stops it at the first record whose kinetic energy exceeds ENERGY_GROWTH x the walls' work,
    and a forced step that stays stable (implicit dashpots, case B) runs to its end."""
    from jaxcrush.dynamics.scan import ENERGY_GROWTH
    from jaxcrush.model.prepare import host_model

    scene = jc.Scene.diametral("A", bond_damping="explicit")
    limit = host_model(tess, scene)[2]["dt_limit"]
    with pytest.warns(UserWarning, match="stability limit"):
        res = jc.simulate(tess, scene, dt=3 * limit, force_dt=True, max_displacement=2e-3, progress=False)
    assert res.status.startswith("diverged: kinetic energy ") and "above its limit, dt_limit" in res.status
    ratio = res.kinetic_energy / np.abs(res.work)
    assert ratio[-1] > ENERGY_GROWTH and np.all(ratio[:-1] <= ENERGY_GROWTH)
    assert int(res.status.split(" by step ")[1].split()[0]) == res.steps
    # The bonds' stability is the question, not the contact solve's accuracy: few iterations.
    stable = jc.Scene.diametral("B", bond_damping="implicit", solver=jc.Solver(max_iter=100))
    limit = host_model(tess, stable)[2]["dt_limit"]
    with pytest.warns(UserWarning, match="stability limit"):
        res = jc.simulate(tess, stable, dt=3 * limit, force_dt=True, max_displacement=1e-3, progress=False)
    assert not res.status.startswith("diverged")


def test_implicit_springs_take_four_times_the_springs_limit(tess):
    # The springs' explicit limit stays the reference; the step limit of implicit springs is
    # IMPLICIT_SPRINGS_STEP times it (an accuracy bound), named in the refusal above it.
    from jaxcrush.model.prepare import IMPLICIT_SPRINGS_STEP, host_model, prepare_host

    explicit = host_model(tess, jc.Scene.diametral("A"))[2]
    scene = jc.Scene.diametral("A", bond_springs="implicit")
    info = host_model(tess, scene)[2]
    assert info["dt_explicit"] == pytest.approx(explicit["dt_limit"], rel=1e-12)
    assert info["dt_limit"] == pytest.approx(IMPLICIT_SPRINGS_STEP * explicit["dt_limit"], rel=1e-12)
    host, _, full = prepare_host(tess, scene)
    assert float(host.dt) == pytest.approx(0.9 * info["dt_limit"], rel=1e-12)
    # The springs' stiffness makes the bond rows stiffer, so the Jacobi step shrinks.
    assert full["jacobi_lambda_max"] > prepare_host(tess, jc.Scene.diametral("A"), dt=float(host.dt),
                                                    force_dt=True)[2]["jacobi_lambda_max"]
    with pytest.raises(ValueError, match=r"above the implicit springs' step limit \(4x their explicit limit\)"):
        prepare_host(tess, scene, dt=1.01 * info["dt_limit"])


def test_stops_at_the_displacement_or_after_the_peak(tess):
    res = jc.simulate(tess, jc.Scene.diametral("A"), max_displacement=4e-4, stop_after_peak=None,
                      progress=False)
    assert res.status == "max displacement"
    assert res.top_displacement[-1] == pytest.approx(4e-4, rel=0.05)
    res = jc.simulate(tess, jc.Scene.diametral("A"), max_displacement=2e-2, stop_after_peak=0.5,
                      progress=False)
    assert res.status == "force drop"
    assert res.wall_normal_force[-1, 0] < 0.5 * res.fmax
    assert res.top_displacement[-1] > res.delta_crit


@pytest.mark.slow
def test_float32_follows_float64(tess):
    kw = dict(max_displacement=1.2e-3, stop_after_peak=None, progress=False)
    r64 = jc.simulate(tess, jc.Scene.diametral("A"), **kw)
    r32 = jc.simulate(tess, jc.Scene.diametral("A", dtype="float32"), **kw)
    assert r32.wall_normal_force.dtype == np.float32
    first = int(np.argmax(r64.broken_count.sum(axis=1) > 0))
    # Before the first break the two agree to the precision of the (unconverged) contact
    # solve, which rounding perturbs: ~0.3 % per record.
    np.testing.assert_allclose(r32.wall_normal_force[:first, 0], r64.wall_normal_force[:first, 0],
                               rtol=1e-2, atol=1e-3 * r64.fmax)


@pytest.mark.parametrize("kwargs, match", [
    (dict(max_displacement=-1.0), "max_displacement"),
    (dict(stop_after_peak=1.5), "stop_after_peak"),
    (dict(record_interval=0.0), "record_interval"),
    (dict(max_steps=0), "max_steps must be None or an integer >= 1"),
    (dict(max_steps=-5), "max_steps must be None or an integer >= 1"),
    (dict(dt=float("nan")), "dt must be"),
    (dict(dt="0.01"), "dt must be None or a finite number > 0, got '0.01'"),
    (dict(dt_safety="0.9"), "dt_safety must lie in"),
    (dict(params=jc.Params(sigma_n=-1.0)), "sigma_n"),
    (dict(params=jc.Params(k_t=0.0)), "k_t = 0 but the scene has tangential"),
    (dict(params=jc.Params(mu_cells=0.3)), "mu_cells"),
])
def test_bad_run_arguments_are_refused_before_any_work(tess, kwargs, match):
    with pytest.raises(ValueError, match=match):
        jc.simulate(tess, jc.Scene.diametral("A"), progress=False, **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(case="C"), "case"),
    (dict(theta=0.2), "theta"),
    (dict(points_per_face=2), "points_per_face"),
    (dict(dtype="float16"), "dtype"),
    (dict(contact_correction=0.0), "contact_correction"),
    (dict(bond_forces="springs"), "bond_forces"),
    (dict(bond_damping="semi"), "bond_damping"),
    (dict(contact_stiffness=-1.0), r"contact_stiffness must be None \(rigid\) or a finite number > 0, got -1.0"),
    (dict(contact_stiffness=10.0, contact_law="velocity"), "needs contact_law='gap'"),
])
def test_bad_scenes_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jc.Scene.diametral(**kwargs)


def test_arguments_of_the_wrong_kind_are_refused_by_name(tess):
    scene = jc.Scene.diametral("A")
    for args, match in [((tess, "A"), "scene must be a Scene"), ((tess, None), "scene must be a Scene"),
                        ((tess, scene, "A"), "params must be a Params or None"),
                        (("grain", scene), "tessellation must be a Tessellation")]:
        with pytest.raises(ValueError, match=match):
            jc.simulate(*args, progress=False)
    with pytest.raises(ValueError, match="ensemble member 1 must be a jc.Member"):
        jc.simulate_ensemble([jc.Member(tess, scene), (tess, scene)], progress=False)


def test_a_record_interval_below_one_step_is_warned_about_and_gives_one_record_per_step(tess):
    with pytest.warns(UserWarning, match=r"record_interval 1e-09 d is below one time step's wall travel"):
        res = jc.simulate(tess, jc.Scene.diametral("A"), record_interval=1e-9, max_steps=6, progress=False)
    assert res.record_every == 1 and len(res.time) == res.steps == 6
