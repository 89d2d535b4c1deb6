import numpy as np
import pytest
from scipy.spatial import cKDTree

import jaxcrush as jc


def test_seeds_are_reproducible_and_inside():
    dom = jc.Prism()
    a = jc.random_seeds(dom, 300, seed=7)
    b = jc.random_seeds(dom, 300, seed=7)
    c = jc.random_seeds(dom, 300, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert a.shape == (300, 3) and np.all(dom.contains(a))


def test_seeds_are_uniform():
    # The fraction inside the inner half-radius cylinder is 1/4 of the volume.
    s = jc.random_seeds(jc.Prism(), 20000, seed=1)
    frac = np.mean(np.hypot(s[:, 0], s[:, 1]) < 0.25)
    assert abs(frac - 0.25) < 4 * np.sqrt(0.25 * 0.75 / 20000)


def test_hard_core_distance_is_respected():
    dom = jc.Box([0, 0, 0], [1, 1, 1])
    s = jc.random_seeds(dom, 400, seed=2, min_distance=0.08)
    d, _ = cKDTree(s).query(s, k=2)
    assert d[:, 1].min() >= 0.08
    np.testing.assert_array_equal(s, jc.random_seeds(dom, 400, seed=2, min_distance=0.08))


def test_bad_seed_requests():
    dom = jc.Box()
    with pytest.raises(ValueError, match="n_cells"):
        jc.random_seeds(dom, 1)
    with pytest.raises(ValueError, match="min_distance"):
        jc.random_seeds(dom, 100, min_distance=-0.1)
    with pytest.raises(ValueError, match=r"min_distance=0.5 is too large.*<= "):
        jc.random_seeds(dom, 100, min_distance=0.5)
    # Below the jamming bound, but past what sequential addition reaches: bounded attempts.
    with pytest.raises(ValueError, match="placed only"):
        jc.random_seeds(dom, 1000, min_distance=0.097)


@pytest.mark.parametrize("seed", [-1, float("nan"), 1.5, "0", None, True])
def test_a_seed_that_is_not_a_count_is_refused_by_name(seed):
    with pytest.raises(ValueError, match=r"seed must be an integer >= 0 .* got "):
        jc.tessellate_cylinder(20, seed=seed)


def test_a_grain_too_large_for_the_memory_is_refused_before_any_work(monkeypatch):
    from jaxcrush.grain import tessellation

    monkeypatch.setattr(tessellation, "available_memory", lambda: 2**30)
    with pytest.raises(ValueError, match=r"n_cells=100000 needs about 3.8 GiB .* n_cells must be <= 26214"):
        jc.tessellate_cylinder(100_000)
    with pytest.raises(ValueError, match=r"n_cells=100000 needs about"):
        jc.tessellate(np.zeros((100_000, 3)), jc.Box())
