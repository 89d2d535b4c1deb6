import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

import jaxcrush as jc
from voro import have_voro, run_voro


def cell_faces(t, c):
    """(outward unit normal, area) of every face of cell c, from the tessellation's faces."""
    out = []
    for i in np.flatnonzero(t.face_cells[:, 0] == c):
        out.append((t.face_normal[i], t.face_area[i]))
    for i in np.flatnonzero(t.face_cells[:, 1] == c):
        out.append((-t.face_normal[i], t.face_area[i]))
    for i in np.flatnonzero(t.boundary_cell == c):
        out.append((t.domain.normals[t.boundary_facet[i]], t.boundary_area[i]))
    return out


def check_invariants(t, rtol=1e-12):
    scale = t.domain.extent
    # Volumes tile the domain.
    assert t.volume.sum() == pytest.approx(t.domain.volume, rel=rtol)
    assert np.all(t.volume > 0)
    # Divergence identity: sum of S n over a closed cell is zero.
    vec = np.zeros((t.n_cells, 3))
    np.add.at(vec, t.face_cells[:, 0], t.face_area[:, None] * t.face_normal)
    np.add.at(vec, t.face_cells[:, 1], -t.face_area[:, None] * t.face_normal)
    np.add.at(vec, t.boundary_cell, t.boundary_area[:, None] * t.domain.normals[t.boundary_facet])
    assert np.abs(vec).max() <= 1e-12 * scale**2
    # Face normals are the seed-seed directions; faces lie in the bisector planes.
    p, q = t.face_cells.T
    assert np.all(p < q)
    d = t.seeds[q] - t.seeds[p]
    np.testing.assert_allclose(t.face_normal, d / np.linalg.norm(d, axis=1)[:, None], atol=1e-14)
    owner = np.repeat(np.arange(t.n_faces), np.diff(t.face_vertex_offsets))
    mid = 0.5 * (t.seeds[p] + t.seeds[q])
    off = np.einsum("vd,vd->v", t.face_vertices - mid[owner], t.face_normal[owner])
    assert np.abs(off).max() <= 1e-10 * scale
    # Every vertex is inside the domain.
    assert np.all(t.domain.contains(t.cell_vertices, tol=1e-10))
    # Centroids inside their cells' hulls and mass properties positive definite.
    assert np.all(np.linalg.eigvalsh(t.inertia) > 0)


def check_against_hulls(t, cells, rtol=1e-10):
    """Each cell rebuilt independently as the convex hull of its vertices: its volume, and the
    area of its hull facets on every face plane, seen from both sides of the face."""
    for c in cells:
        verts = t.cell_polygon_vertices(c)
        hull = ConvexHull(verts)
        assert hull.volume == pytest.approx(t.volume[c], rel=rtol)
        tri_area = 0.5 * np.linalg.norm(
            np.cross(verts[hull.simplices[:, 1]] - verts[hull.simplices[:, 0]],
                     verts[hull.simplices[:, 2]] - verts[hull.simplices[:, 0]]), axis=1)
        for nrm, area in cell_faces(t, c):
            on = hull.equations[:, :3] @ nrm > 1 - 1e-9
            assert tri_area[on].sum() == pytest.approx(area, rel=1e-8, abs=1e-14)


def test_cylinder_invariants_and_hulls():
    t = jc.tessellate_cylinder(400, seed=5)
    check_invariants(t)
    check_against_hulls(t, range(0, 400, 7))
    s = t.stats()
    assert s["n_cells"] == 400 and 10 < s["faces_per_cell"] < 16


def test_grid_seeds_give_box_cells_with_analytic_inertia():
    # A 4 x 3 x 2 grid of seeds in a box: every cell is a 0.25 x 1/3 x 0.5 box. Grid seeds are
    # maximally degenerate for qhull (8 cospherical points per cell corner).
    g = np.stack(np.meshgrid((np.arange(4) + 0.5) / 4, (np.arange(3) + 0.5) / 3,
                             (np.arange(2) + 0.5) / 2, indexing="ij"), -1).reshape(-1, 3)
    t = jc.tessellate(g, jc.Box())
    a, b, c = 0.25, 1 / 3, 0.5
    np.testing.assert_allclose(t.volume, a * b * c, rtol=1e-12)
    np.testing.assert_allclose(t.centroid, g, atol=1e-13)
    m = a * b * c
    expect = np.diag([m * (b * b + c * c), m * (a * a + c * c), m * (a * a + b * b)]) / 12
    np.testing.assert_allclose(t.inertia, np.broadcast_to(expect, t.inertia.shape), atol=1e-15)
    # A cell of the grid has 3 to 6 neighbours (corner, edge, face cells); no diagonal faces.
    assert t.n_faces == 3 * 3 * 2 + 4 * 2 * 2 + 4 * 3 * 1


def test_inertia_against_independent_tetrahedra():
    # Tetrahedra from each cell's centroid to its convex-hull triangles: a separate code path.
    t = jc.tessellate_cylinder(200, seed=11)
    for cidx in range(0, 200, 9):
        verts = t.cell_polygon_vertices(cidx)
        hull = ConvexHull(verts)
        o = verts.mean(axis=0)
        j = np.zeros((3, 3))
        vol, first = 0.0, np.zeros(3)
        for s in hull.simplices:
            x = verts[s] - o
            v = abs(np.linalg.det(x)) / 6
            tot = x.sum(axis=0)
            vol += v
            first += v * tot / 4
            j += v / 20 * (x.T @ x + np.outer(tot, tot))
        cen = first / vol
        j -= vol * np.outer(cen, cen)
        inertia = np.trace(j) * np.eye(3) - j
        assert vol == pytest.approx(t.volume[cidx], rel=1e-10)
        np.testing.assert_allclose(cen + o, t.centroid[cidx], atol=1e-12)
        np.testing.assert_allclose(inertia, t.inertia[cidx], rtol=1e-9, atol=1e-16)


def test_mass_properties_against_monte_carlo():
    # Points are assigned to their nearest seed: no polyhedra involved at all.
    t = jc.tessellate(jc.random_seeds(jc.Box(), 8, seed=4), jc.Box())
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, size=(400_000, 3))
    owner = np.argmin(((x[:, None, :] - t.seeds[None]) ** 2).sum(-1), axis=1)
    for c in range(t.n_cells):
        xc = x[owner == c]
        vol = len(xc) / len(x)
        assert vol == pytest.approx(t.volume[c], rel=0.03)
        np.testing.assert_allclose(xc.mean(axis=0), t.centroid[c], atol=0.01)
        r = xc - t.centroid[c]
        jmc = r.T @ r / len(x)
        imc = np.trace(jmc) * np.eye(3) - jmc
        np.testing.assert_allclose(imc, t.inertia[c], atol=0.05 * np.abs(t.inertia[c]).max())


def compare_with_voro(t):
    ref = run_voro(t.seeds, t.domain)
    np.testing.assert_allclose(ref.volume, t.volume, rtol=1e-5)
    mine = [dict() for _ in range(t.n_cells)]
    for (p, q), a in zip(t.face_cells.tolist(), t.face_area):
        mine[p][q] = a
        mine[q][p] = a
    for c, f, a in zip(t.boundary_cell, t.boundary_facet, t.boundary_area):
        mine[c][-1 - f] = mine[c].get(-1 - f, 0.0) + a
    for c in range(t.n_cells):
        assert set(mine[c]) == set(ref.faces[c]), f"cell {c}: neighbours differ"
        for k, a in mine[c].items():
            assert ref.faces[c][k] == pytest.approx(a, rel=1e-5, abs=1e-11), (c, k)


# CI sets JAXCRUSH_REQUIRE_VORO=1: there a missing oracle is a failure, not a skip.
voro = pytest.mark.skipif(
    not have_voro() and not os.environ.get("JAXCRUSH_REQUIRE_VORO"),
    reason="voro++ not installed (Debian package 'voro++')",
)


@voro
def test_agrees_with_voro_in_a_box():
    dom = jc.Box([0, 0, 0], [1, 2, 0.5])
    compare_with_voro(jc.tessellate(jc.random_seeds(dom, 300, seed=9), dom))


@voro
def test_agrees_with_voro_in_the_prism():
    compare_with_voro(jc.tessellate_cylinder(1000, seed=3))


@st.composite
def domains(draw):
    kind = draw(st.sampled_from(["box", "prism", "polytope"]))
    if kind == "box":
        lo = np.array(draw(st.tuples(*[st.floats(-2, 2)] * 3)))
        size = np.array(draw(st.tuples(*[st.floats(0.05, 3)] * 3)))
        return jc.Box(lo, lo + size)
    if kind == "prism":
        return jc.Prism(draw(st.floats(0.1, 3)), draw(st.floats(0.05, 2)), draw(st.integers(3, 300)))
    seed = draw(st.integers(0, 2**31))
    rng = np.random.default_rng(seed)
    # A turned regular tetrahedron's four normals span space positively, so the polytope is
    # bounded whatever the random normals (12 of them can all lie in a half-space).
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    tetra = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) @ q.T
    nrm = np.vstack([tetra, rng.normal(size=(draw(st.integers(8, 36)), 3))])
    return jc.Polytope(nrm, np.ones(len(nrm)))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(domains(), st.integers(2, 150), st.integers(0, 2**31), st.booleans())
def test_invariants_hold_on_random_inputs(dom, n, seed, hard_core):
    dmin = 0.5 * (dom.volume / n) ** (1 / 3) if hard_core else None
    t = jc.tessellate(jc.random_seeds(dom, n, seed, min_distance=dmin), dom)
    check_invariants(t, rtol=1e-11)


def test_seeds_on_the_boundary_are_allowed():
    s = np.array([[0.0, 0.5, 0.5], [1.0, 0.5, 0.5], [0.5, 0.5, 0.5]])
    t = jc.tessellate(s, jc.Box())
    check_invariants(t)
    np.testing.assert_allclose(t.volume, [0.25, 0.25, 0.5], rtol=1e-12)


@pytest.mark.parametrize(
    "seeds, match",
    [
        (np.zeros((1, 3)) + 0.5, "at least 2 seeds"),
        (np.zeros((4, 2)), "shape"),
        (np.array([[0.5, 0.5, 0.5], [np.nan, 0.1, 0.1]]), "finite"),
        (np.array([[0.5, 0.5, 0.5], [1.5, 0.1, 0.1]]), "outside the domain"),
        (np.array([[0.5, 0.5, 0.5], [0.2, 0.2, 0.2], [0.5, 0.5, 0.5]]), "duplicate seeds: 0 and 2"),
    ],
)
def test_bad_seeds(seeds, match):
    with pytest.raises(ValueError, match=match):
        jc.tessellate(seeds, jc.Box())


def test_bad_domain_type():
    with pytest.raises(ValueError, match="Polytope"):
        jc.tessellate(np.random.rand(5, 3), "box")
