"""The smooth breakage model and the derivatives of Fmax (forward and reverse mode)."""

import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush._bonds import damage_ramp
from jaxcrush._gradients import fmax_and_grad, smooth_max


def test_damage_ramp_and_smooth_max():
    r = np.array([0.0, 0.9, 0.95, 1.0, 1.05, 1.1, 2.0])
    np.testing.assert_allclose(damage_ramp(r, 0.1), [0, 0, 0, 0.5, 1, 1, 1], atol=1e-15)
    assert float(smooth_max(np.array([1.0, 3.0, 2.0]), 0.01)) == pytest.approx(3.0, rel=1e-12)
    assert float(smooth_max(np.array([3.0, 3.0, 1.0]), 0.01)) == pytest.approx(3.0 + 0.03 * np.log(2), rel=1e-12)


@pytest.fixture(scope="module")
def grain():
    return jc.tessellate_cylinder(40, seed=0)


def test_smooth_model_approaches_the_brittle_one(grain):
    brittle = jc.simulate(grain, jc.Scene.diametral("A"), progress=False)
    smooth = jc.Scene.diametral("A", bond_breakage="smooth")
    gaps = [abs(jc.simulate(grain, smooth, jc.Params(break_width=w), progress=False).fmax - brittle.fmax)
            for w in (0.4, 0.02)]
    # A wide ramp softens the bonds well before their strength; a narrow one is brittle.
    assert gaps[0] > 0.05 * brittle.fmax and gaps[1] < 0.5 * gaps[0], gaps


def test_forward_and_reverse_mode_agree_and_per_bond_maps_sum_up(grain):
    scene = jc.Scene.diametral("A", bond_breakage="smooth")
    params = jc.Params(break_width=0.2)
    wrt = ("k_n", "sigma_n", "mu_walls")
    fwd = fmax_and_grad(grain, scene, params, wrt=wrt, n_records=12)
    rev = fmax_and_grad(grain, scene, params, wrt=wrt, mode="reverse", per_bond=("sigma_n",), n_records=12)
    assert rev.fmax == pytest.approx(fwd.fmax, rel=1e-12)
    assert fwd.fmax_hard <= fwd.fmax <= fwd.fmax_hard * (1 + 0.01 * np.log(12))
    for k in ("k_n", "mu_walls"):
        assert rev.grad[k] == pytest.approx(fwd.grad[k], rel=1e-9)
    assert rev.grad["sigma_n"].shape == (grain.n_faces,)
    assert rev.grad["sigma_n"].sum() == pytest.approx(fwd.grad["sigma_n"], rel=1e-9, abs=1e-12)


def test_bad_requests_are_refused(grain):
    scene = jc.Scene.diametral("A", bond_breakage="smooth")
    with pytest.raises(ValueError, match="wrt: 'sigma' is not a Params field"):
        fmax_and_grad(grain, scene, wrt=("sigma",), n_records=2)
    with pytest.raises(ValueError, match="per-bond derivatives need mode='reverse'"):
        fmax_and_grad(grain, scene, wrt=("sigma_n",), per_bond=("sigma_n",), n_records=2)
    with pytest.raises(ValueError, match="mode must be 'forward' or 'reverse'"):
        fmax_and_grad(grain, scene, mode="adjoint", n_records=2)
    with pytest.raises(ValueError, match="bond_breakage must be one of"):
        jc.Scene.diametral("A", bond_breakage="soft")
    with pytest.raises(ValueError, match="Params.break_width must be finite and > 0"):
        jc.simulate(grain, scene, jc.Params(break_width=0.0), progress=False)
