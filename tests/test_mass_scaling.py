"""Mass scaling (``Scene.mass_scaling``, ``model.mass_scaling``): the stiffest cells made heavier
until the stability limit is the asked multiple of the faithful one, checked against dense
eigenvalues; the scaled dynamics conserves energy at its longer step."""

import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush.model import stability
from jaxcrush.model.prepare import host_model, prepare_host


def _dense_stiffness(host, params, scene):
    """Dense ``M^-1/2 K M^-1/2`` of the bonds (the symmetric form of ``stability_limit``)."""
    b, bond, comps = stability._bond_rows(host, scene.bond_tangential, scene.bond_forces == "energy")
    stiff, _ = stability._bond_coefficients(host, params, bond, comps)
    a = (b @ stability._mass_factor(host).T).toarray()
    return a.T @ (stiff[:, None] * a)


@pytest.fixture(scope="module")
def tess():
    return jc.tessellate_cylinder(40, seed=0)


def test_cell_frequencies_are_the_diagonal_blocks_of_the_dense_operator(tess):
    scene = jc.Scene.diametral("A")
    host, params, info = host_model(tess, scene)
    dense = _dense_stiffness(host, params, scene)
    want = [np.sqrt(np.linalg.eigvalsh(dense[6 * c:6 * c + 6, 6 * c:6 * c + 6]).max()) for c in range(tess.n_cells)]
    got = stability.cell_frequencies(host, params, True, True)
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # A principal block's largest eigenvalue is at most the whole operator's.
    assert got.max() <= np.sqrt(np.linalg.eigvalsh(dense).max()) * (1 + 1e-12)


@pytest.mark.parametrize("case, gain", [("A", 2.0), ("B", 1.5), ("A", 1.5)])
def test_the_scaled_limit_is_the_asked_multiple(tess, case, gain):
    faithful, params, info0 = host_model(tess, jc.Scene.diametral(case))
    scene = jc.Scene.diametral(case, mass_scaling=gain)
    host, _, info = host_model(tess, scene, params)
    factor = host.mass / faithful.mass
    # Only masses and inertias change, by one factor >= 1 per cell; the geometry stays.
    assert np.all(factor >= 1.0) and np.any(factor > 1.0)
    np.testing.assert_allclose(host.inertia, faithful.inertia * factor[:, None, None], rtol=1e-14)
    np.testing.assert_array_equal(host.bond_arm, faithful.bond_arm)
    np.testing.assert_array_equal(host.face_arm, faithful.face_arm)
    summary = info["mass_scaling"]
    assert summary["cells"] == int(np.sum(factor > 1.0)) < tess.n_cells
    assert summary["largest_factor"] == pytest.approx(factor.max())
    assert summary["mass_added"] == pytest.approx(np.sum(host.mass - faithful.mass) / np.sum(faithful.mass))
    # The dense spectra: the implicit dashpots' limit is 2 / omega_max.
    omega0 = np.sqrt(np.linalg.eigvalsh(_dense_stiffness(faithful, params, scene)).max())
    omega = np.sqrt(np.linalg.eigvalsh(_dense_stiffness(host, params, scene)).max())
    assert info0["dt_limit"] == pytest.approx(2 / omega0, rel=1e-3)
    assert info["dt_limit"] == pytest.approx(2 / omega, rel=1e-3)
    assert info["dt_limit_unscaled"] == info0["dt_limit"]
    assert 2 / omega >= gain * (2 / omega0) * (1 - 1e-3)
    # The cells scaled are the fastest ones.
    frequency = stability.cell_frequencies(faithful, params, scene.bond_tangential, True)
    assert frequency[factor > 1.0].min() >= frequency[factor == 1.0].max()


def test_no_scaling_leaves_the_model_as_it_was(tess):
    a, _, info_a = prepare_host(tess, jc.Scene.diametral("A"))
    b, _, info_b = prepare_host(tess, jc.Scene.diametral("A", mass_scaling=1.0))
    np.testing.assert_array_equal(a.mass, b.mass)
    assert info_a == info_b and "mass_scaling" not in info_a


def test_scaled_energy_bonds_conserve_energy_at_the_longer_step(tess):
    """At twice the step, work = kinetic + elastic + dissipated at every record, through the
    peak and the first breaks (the kinetic energy of the scaled masses: the dynamics run)."""
    faithful = jc.simulate(tess, jc.Scene.diametral("A"), max_displacement=3e-3, progress=False)
    res = jc.simulate(tess, jc.Scene.diametral("A", mass_scaling=2.0), max_displacement=3e-3, progress=False)
    assert res.dt >= 2.0 * faithful.dt * (1 - 1e-3)
    assert res.steps <= 0.51 * faithful.steps + 1
    assert res.broken_count[-1].sum() > 0
    created = res.kinetic_energy + res.elastic_energy + res.dissipated_energy - res.work
    assert np.all(np.abs(created) <= 0.03 * res.work.max())
