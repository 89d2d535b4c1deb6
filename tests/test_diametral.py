"""The diametral test end to end: the quasi-static phase, bookkeeping, the failure pattern,
ensembles by vmap and forward-mode derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

import jaxcrush as jc
from jaxcrush.model.build import stack_models, to_device
from jaxcrush.dynamics.scan import run_records
from jaxcrush.model.prepare import prepare, prepare_host
from jaxcrush.dynamics.state import initial_state
from jaxcrush.dynamics.step import step


@pytest.fixture(scope="module")
def small():
    return jc.tessellate_cylinder(200, seed=2)


@pytest.mark.slow
def test_quasi_static_phase_top_and_bottom_forces_agree(small):
    res = jc.simulate(small, jc.Scene.diametral("A"), max_displacement=1.5e-3, progress=False)
    broken = res.broken_count.sum(axis=1)
    first = int(np.argmax(broken > 0)) if broken.any() else len(broken)
    assert first > 10, "bonds broke right away"
    top, bottom = res.wall_normal_force[:first, 0], res.wall_normal_force[:first, 1]
    late = slice(first // 2, first)  # past the start-up transient
    np.testing.assert_allclose(bottom[late], top[late], rtol=0.01)
    # Linear before the first break: force proportional to displacement.
    slope = np.polyfit(res.top_displacement[late], top[late], 1)
    fit = np.polyval(slope, res.top_displacement[late])
    assert np.max(np.abs(fit - top[late])) < 0.02 * top[late].max()
    assert res.max_penetration.max() < 1e-4 * 1.0  # well below the wall travel


@pytest.mark.slow
def test_momentum_and_energy_bookkeeping(small):
    # Energy-consistent bonds: work = kinetic + elastic + dissipated, to the integrator's
    # error. Linear momentum = the walls' total impulse, for either bond model.
    # The explicit dashpots' energy form (the implicit one closes to 0.4 % here, its larger
    # step's error: tests/test_bonds.py).
    for mode in ("energy", "points"):
        scene = jc.Scene.diametral("A", bond_forces=mode, bond_damping="explicit" if mode == "energy" else None)
        model, params, _ = prepare(small, scene)
        state = initial_state(model, scene)

        def body(s, _):
            s, info = step(scene, model, params, s)
            return s, info.wall_impulse.sum(axis=0)

        state, impulses = jax.jit(lambda s: jax.lax.scan(body, s, None, length=1500))(state)
        momentum = np.asarray(jnp.sum(model.mass[:, None] * state.velocity, axis=0))
        np.testing.assert_allclose(momentum, np.asarray(impulses).sum(axis=0), rtol=1e-9, atol=1e-18)
        if mode == "energy":
            rec = run_records(scene, model, params, state, 1, 1)[1]
            w, ke, el, dis = (float(rec[k][0]) for k in ("work", "kinetic_energy", "elastic_energy",
                                                        "dissipated_energy"))
            assert w > 0
            assert abs(w - ke - el - dis) < 1e-3 * w


@pytest.mark.slow
def test_implicit_dashpots_follow_the_explicit_curve_at_a_larger_step(small):
    # The dashpots only damp the transients: in the quasi-static phase the implicit variant,
    # at its ~6x larger step, must give the explicit scheme's force-displacement curve. Its
    # solver is pinned at APGD 200: the default's 100 iterations per step (at relaxation 1.3)
    # leave about 1 % of solver error on this curve at N = 200, which is not the dashpots'.
    runs = {}
    for damping, solver in (("explicit", {}), ("implicit", {"solver": jc.Solver(max_iter=200)})):
        runs[damping] = jc.simulate(small, jc.Scene.diametral("A", bond_damping=damping, **solver),
                                    max_displacement=4e-4, progress=False)
    exp, imp = runs["explicit"], runs["implicit"]
    assert imp.dt > 4 * exp.dt
    assert imp.broken_count.sum() == 0 and exp.broken_count.sum() == 0
    # Compared where both ran (np.interp would hold the explicit run's last value beyond it).
    late = (imp.top_displacement > 2e-4) & (imp.top_displacement <= exp.top_displacement[-1])
    assert late.sum() >= 5
    ref = np.interp(imp.top_displacement[late], exp.top_displacement, exp.wall_normal_force[:, 0])
    np.testing.assert_allclose(imp.wall_normal_force[late, 0], ref, rtol=0.01)
    # The step still closes the momentum balance and the walls' forces agree.
    np.testing.assert_allclose(imp.wall_normal_force[late, 1], imp.wall_normal_force[late, 0], rtol=0.01)


@pytest.mark.slow
def test_implicit_springs_follow_the_explicit_curve_at_a_larger_step(small):
    # Implicit springs at their default step (IMPLICIT_SPRINGS_STEP x the springs' explicit
    # limit) give the explicit springs' quasi-static curve, and (energy-form bonds) create no
    # energy: what the balance misses is backward Euler's numerical damping, >= 0.
    runs = {s: jc.simulate(small, jc.Scene.diametral("A", bond_springs=s), max_displacement=6e-4, progress=False)
            for s in ("explicit", "implicit")}
    exp, imp = runs["explicit"], runs["implicit"]
    assert imp.dt > 3.5 * exp.dt
    late = (imp.top_displacement > 2e-4) & (imp.top_displacement <= exp.top_displacement[-1])
    assert late.sum() >= 5
    ref = np.interp(imp.top_displacement[late], exp.top_displacement, exp.wall_normal_force[:, 0])
    # 1.0 % apart here (2026-12-23); 100 iterations instead of the default's 400: 45 %.
    np.testing.assert_allclose(imp.wall_normal_force[late, 0], ref, rtol=0.02)
    missing = imp.work - imp.kinetic_energy - imp.elastic_energy - imp.dissipated_energy
    assert np.all(missing >= -1e-3 * imp.work.max()) and np.all(missing <= 0.05 * imp.work.max())


def crack_statistics(tess, res, split_at=2.5):
    """Broken bonds at the peak: how many lie within 0.1 d of x = 0, and how many right under
    the walls (|y| > 0.4); and the fragment masses at ``split_at`` delta_crit."""
    peak = int(np.argmax(res.wall_normal_force[:, 0]))
    step_at = (peak + 1) * res.record_every
    broken = (res.bond_break_step >= 0) & (res.bond_break_step < step_at)
    x = tess.face_centroid[broken]
    near = np.mean(np.abs(x[:, 0]) < 0.1)
    under = np.mean(np.abs(x[:, 1]) > 0.4)
    late = min(int(np.searchsorted(res.top_displacement, split_at * res.delta_crit)), len(res.time) - 1)
    late = (late + 1) * res.record_every
    intact = ~((res.bond_break_step >= 0) & (res.bond_break_step < late))
    p, q = tess.face_cells[intact].T
    graph = coo_matrix((np.ones(len(p)), (p, q)), shape=(tess.n_cells,) * 2)
    _, label = connected_components(graph, directed=False)
    mass = np.bincount(label, weights=tess.volume) / tess.volume.sum()
    order = np.argsort(mass)[::-1]
    side = [np.average(tess.centroid[label == k, 0], weights=tess.volume[label == k]) for k in order[:2]]
    return broken.sum(), near, under, mass[order], side


@pytest.mark.slow
def test_diametral_failure_pattern_n500():
    # N = 500 (seed 1, the energy-form bond forces of case A): all of the bonds broken at the
    # peak within 0.1 d of x = 0, 29 % under the walls; the crack percolates at 3.1
    # delta_crit (0.21 Fmax), two halves of 0.49 and 0.45 of the mass by 4.4 delta_crit.
    # (The "points" form split it by 2.5 delta_crit.)
    tess = jc.tessellate_cylinder(500, seed=1)
    res = jc.simulate(tess, jc.Scene.diametral("A"), max_displacement=5e-3, stop_after_peak=None,
                      progress=False)
    force = res.wall_normal_force[:, 0]
    peak = int(np.argmax(force))
    # Quasi-brittle: a linear rise, a peak, then a decay, no breaks at small displacement.
    assert 0.6 * len(force) > peak > 5
    assert res.broken_count[: peak // 3].sum() == 0
    after = res.top_displacement > 1.5 * res.delta_crit
    assert force[after].max() < 0.9 * res.fmax
    n_broken, near, under, mass, side = crack_statistics(tess, res, split_at=4.0)
    assert n_broken > 10
    assert near > 0.7, f"only {near:.0%} of the bonds broken at the peak lie near x = 0"
    assert under < 0.5, f"{under:.0%} of the bonds broken at the peak lie under the walls"
    # Split by 4 delta_crit: two main fragments, one each side of x = 0 (secondary cracks,
    # e.g. a wedge under a wall, may chip off smaller pieces; which ones depends on the last
    # bits of the arithmetic after the peak).
    assert mass[1] > 0.2 and mass[0] + mass[1] > 0.7, mass[:4]
    assert side[0] * side[1] < 0, side


@pytest.mark.slow
def test_vmap_over_padded_tessellations_equals_single_runs():
    scene = jc.Scene.diametral("A")
    tessellations = [jc.tessellate_cylinder(60, seed=1), jc.tessellate_cylinder(80, seed=2)]
    hosts, singles = [], []
    for tess in tessellations:
        host, params, _ = prepare_host(tess, scene)
        hosts.append(host)
        model = to_device(host, jnp.float64)
        singles.append(run_records(scene, model, params, initial_state(model, scene), 3, 40)[1])
    batch = to_device(stack_models(hosts), jnp.float64)
    states = jax.vmap(lambda m: initial_state(m, scene))(batch)
    _, records = jax.vmap(lambda m, s: run_records(scene, m, params, s, 3, 40))(batch, states)
    # XLA fuses (and contracts multiply-adds) differently in the batched program, and the
    # redundant contact network amplifies last-bit differences over the steps: 1e-10 after
    # 120 steps. The relative impulse change compares non-unique impulses: looser still.
    # Overlaps are differences of O(1) positions: absolute round-off ~1e-17.
    for i, single in enumerate(singles):
        for key, value in single.items():
            rtol = 1e-6 if key == "solver_residual" else 1e-10
            atol = 1e-15 if key == "max_penetration" else 1e-18
            np.testing.assert_allclose(records[key][i], value, rtol=rtol, atol=atol, err_msg=key)


@pytest.mark.slow
def test_forward_derivative_of_fmax_is_finite(small):
    scene = jc.Scene.diametral("A")
    model, params, _ = prepare(small, scene)
    state = initial_state(model, scene)

    def fmax(k):
        p = params.replace(k_n=k, k_t=k)
        return jnp.max(run_records(scene, model, p, state, 10, 20)[1]["wall_normal_force"][:, 0])

    value, slope = jax.jvp(fmax, (jnp.asarray(1.0),), (jnp.asarray(1.0),))
    assert np.isfinite(float(value)) and np.isfinite(float(slope))
    assert float(slope) != 0.0
