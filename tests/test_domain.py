import numpy as np
import pytest
from scipy.spatial import ConvexHull

import jaxcrush as jc


def test_prism_is_inscribed_with_a_vertex_on_top():
    p = jc.Prism(diameter=1.0, thickness=0.5, n_sides=290)
    r = np.hypot(p.vertices[:, 0], p.vertices[:, 1])
    np.testing.assert_allclose(r, 0.5, rtol=1e-14)
    assert np.isclose(p.vertices[:, 1].max(), 0.5, rtol=1e-15)
    assert np.isclose(p.vertices[:, 1].min(), -0.5, rtol=1e-15)  # even n: a vertex at the bottom
    n = 290
    area = 0.5 * n * 0.25 * np.sin(2 * np.pi / n)
    assert p.volume == pytest.approx(0.5 * area, rel=1e-13)
    # The paper's note: the polygon's volume is ~8e-5 below the circle's.
    assert 1 - p.volume / (np.pi / 8) == pytest.approx(1 - np.sin(2 * np.pi / n) / (2 * np.pi / n), rel=1e-6)
    assert p.n_facets == n + 2
    assert p.support([0, 1, 0]) == pytest.approx(0.5)


def test_box_and_general_polytope_volumes():
    b = jc.Box([0, -1, 2], [3, 1, 2.5])
    assert b.volume == pytest.approx(3 * 2 * 0.5, rel=1e-14)
    assert len(b.vertices) == 8
    # A polytope from random tangent planes of the unit sphere, checked against qhull.
    rng = np.random.default_rng(3)
    nrm = rng.normal(size=(40, 3))
    poly = jc.Polytope(nrm, np.ones(40))
    assert poly.volume == pytest.approx(ConvexHull(poly.vertices).volume, rel=1e-12)
    assert np.all(poly.signed_distance(poly.vertices) <= 1e-12)
    for f in range(poly.n_facets):
        ids = poly.facet_vertex_index[poly.facet_vertex_offsets[f]:poly.facet_vertex_offsets[f + 1]]
        if len(ids):
            v = poly.vertices[ids]
            np.testing.assert_allclose(v @ poly.normals[f], poly.offsets[f], atol=1e-12)
            # counter-clockwise seen from outside
            a = np.cross(v[1] - v[0], v[2] - v[0])
            assert a @ poly.normals[f] > 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_sides=2), "n_sides"),
        (dict(diameter=0.0), "diameter"),
        (dict(thickness=-1.0), "thickness"),
        (dict(diameter=float("nan")), "diameter"),
    ],
)
def test_prism_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jc.Prism(**kwargs)


def test_empty_and_unbounded_domains_are_refused():
    eye = np.eye(3)
    with pytest.raises(ValueError, match="unbounded"):
        jc.Polytope(np.r_[eye, [[0, 0, 1.0]]], [1, 1, 1, 2])
    with pytest.raises(ValueError, match="empty"):
        jc.Polytope(np.r_[eye, -eye], [1, 1, 1, -2, 0, 0])
    with pytest.raises(ValueError, match="empty"):
        jc.Box([0, 0, 0], [1, 0, 1])
    with pytest.raises(ValueError, match="finite"):
        jc.Polytope(np.r_[eye, -eye], [1, 1, np.inf, 1, 1, 1])
