"""Post-processing against constructed crack patterns whose answers are known."""

import math

import numpy as np
import pytest

import jaxcrush as jc


@pytest.fixture(scope="module")
def grain():
    return jc.tessellate_cylinder(1500, seed=3)


def crossing(tess, side):
    """Bonds whose two cells lie on different sides of a partition ``side [n_cells]``."""
    p, q = tess.face_cells.T
    return side[p] != side[q]


def test_fragments_of_a_cut_are_the_two_sides(grain):
    side = grain.seeds[:, 0] > 0.1
    frags = jc.fragments(grain, ~crossing(grain, side))
    assert frags.main() == 2 and len(frags.mass) == 2
    expect = np.sort([grain.volume[side].sum(), grain.volume[~side].sum()])[::-1] / grain.volume.sum()
    np.testing.assert_allclose(frags.mass, expect, rtol=1e-12)
    # Labels by decreasing mass: the larger side is fragment 0.
    big = side if grain.volume[side].sum() > grain.volume[~side].sum() else ~side
    assert np.all(frags.label[big] == 0) and np.all(frags.label[~big] == 1)
    whole = jc.fragments(grain, np.ones(grain.n_faces, bool))
    assert whole.main() == 1 and whole.mass[0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="intact must have shape"):
        jc.fragments(grain, np.ones(3, bool))


def test_parts_count_two_sides_joined_by_a_ligament_apart(grain):
    # The cut x = 0 with some of its faces left intact: one fragment, but two parts while the
    # intact faces hold at most LIGAMENT of the section d x h (= 0.5).
    side = grain.seeds[:, 0] > 0.0
    cut = np.flatnonzero(crossing(grain, side))
    area = np.cumsum(grain.face_area[cut])
    section = 0.5
    for fraction, split in ((0.05, True), (0.09, True), (0.2, False)):
        held = cut[: np.searchsorted(area, fraction * section)]  # these faces stay intact
        intact = np.ones(grain.n_faces, bool)
        intact[np.setdiff1d(cut, held)] = False
        assert jc.fragments(grain, intact).main() == 1
        p = jc.parts(grain, intact)
        assert p.main() == (2 if split else 1), fraction
        if split:
            expect = np.sort([grain.volume[side].sum(), grain.volume[~side].sum()])[::-1] / grain.volume.sum()
            np.testing.assert_allclose(p.mass[:2], expect, rtol=1e-12)
            big = side if grain.volume[side].sum() > grain.volume[~side].sum() else ~side
            assert np.all(p.label[big] == 0) and np.all(p.label[~big] == 1)
        np.testing.assert_array_equal(jc.parts(grain, intact, ligament=0).label, jc.fragments(grain, intact).label)
    whole = jc.parts(grain, np.ones(grain.n_faces, bool))
    assert whole.main() == 1 and len(whole.mass) == 1
    with pytest.raises(ValueError, match=r"ligament must lie in \[0, 1\).*got 1.5"):
        jc.parts(grain, np.ones(grain.n_faces, bool), ligament=1.5)
    with pytest.raises(ValueError, match=r"threshold must lie in \(0, 0.5\).*got 0.7"):
        jc.parts(grain, np.ones(grain.n_faces, bool), threshold=0.7)


def test_percolation_is_the_first_record_with_two_main_parts(grain):
    cut = crossing(grain, grain.seeds[:, 0] > 0.0)
    order = np.argsort(-grain.face_centroid[:, 1])  # the crack runs from top to bottom
    break_step = np.full(grain.n_faces, -1)
    cut_faces = order[cut[order]]
    break_step[cut_faces] = np.arange(len(cut_faces))  # one bond per step
    record_every = 7
    top = np.linspace(1e-5, 1e-2, len(cut_faces) // record_every + 3)
    # Without ligaments the cut is complete only once its last bond has broken.
    rec, disp = jc.percolation(grain, break_step, record_every, top, ligament=0)
    assert rec == (len(cut_faces) - 1) // record_every and disp == top[rec]
    # With them, at the first record whose intact rest of the cut is at most LIGAMENT d x h.
    rest = grain.face_area[cut_faces].sum() - np.cumsum(grain.face_area[cut_faces])  # after each step
    ends = (np.arange(len(top)) + 1) * record_every - 1
    first = int(np.argmax(rest[np.minimum(ends, len(rest) - 1)] <= jc.LIGAMENT * 0.5))
    assert jc.percolation(grain, break_step, record_every, top)[0] == first < rec
    assert jc.percolation(grain, np.full(grain.n_faces, -1), record_every, top) == (None, pytest.approx(np.nan, nan_ok=True))


def test_crack_surface_holds_the_broken_faces_with_time_and_mode(grain):
    broken = np.flatnonzero(crossing(grain, grain.seeds[:, 0] > 0.0))
    step = np.full(grain.n_faces, -1)
    mode = np.full(grain.n_faces, -1)
    step[broken], mode[broken] = 10 + np.arange(len(broken)), np.arange(len(broken)) % 3
    mesh = jc.crack_surface(grain, step, mode, dt=0.5)
    data = {k: np.concatenate(v) for k, v in mesh.cell_data.items()}
    np.testing.assert_array_equal(np.sort(data["face_id"]), broken)
    order = np.argsort(data["face_id"])
    # A bond broken in step k: the step ends at (k + 1) dt, the records' convention.
    np.testing.assert_allclose(data["break_time"][order], 0.5 * (step[broken] + 1))
    np.testing.assert_array_equal(data["break_mode"][order], mode[broken])
    assert data["area"].sum() == pytest.approx(grain.face_area[broken].sum(), rel=1e-12)


def test_damage_zone_width_of_a_band(grain):
    x = grain.face_centroid[:, 0]
    cut = crossing(grain, grain.seeds[:, 0] > 0.0)
    assert np.isnan(jc.damage_zone_width(grain, np.zeros(grain.n_faces, bool)))
    # A clean cut: the band is the cut's own roughness, its faces' centroids within s of x = 0.
    spread = np.abs(x[cut]).max()
    thin = jc.damage_zone_width(grain, cut)
    assert thin <= 2 * spread < 0.15
    # Plus a third of the faces within h of the plane (micro-cracks that separate nothing).
    # Against the ideal crack x = 0: twice the area-weighted 90 % quantile of |x| over the
    # broken faces, within twice the spread s (the crack's mean line lies within s of x = 0).
    pick = np.random.default_rng(0).uniform(size=grain.n_faces) < 0.3
    for h in (0.1, 0.2):
        broken = cut | (pick & (np.abs(x) < h))
        d, w = np.abs(x[broken]), grain.face_area[broken]
        order = np.argsort(d)
        ideal = 2 * d[order][np.searchsorted(np.cumsum(w[order]) / w.sum(), 0.9)]
        assert ideal > h
        width = jc.damage_zone_width(grain, broken)
        assert ideal - 2 * spread <= width <= ideal + 2 * spread


@pytest.mark.parametrize("alpha", [math.pi / 6, math.pi / 3])
def test_crack_pattern_rule(grain, alpha):
    x, y = grain.seeds[:, 0], grain.seeds[:, 1]
    diametral = crossing(grain, x > 0)
    assert jc.classify_pattern(grain, diametral, None) == "diametral"
    assert jc.classify_pattern(grain, np.zeros(grain.n_faces, bool), alpha) == "intact"
    # Two cuts from the top contact to the lateral contacts: the lines through T = (0, R)
    # and L = (+-R sin alpha, -R cos alpha); cells are labelled by the side of each line.
    r = 0.5
    sides = []
    for s in (1.0, -1.0):
        lx, ly = s * r * math.sin(alpha), -r * math.cos(alpha)
        sides.append(np.sign((lx - 0) * (y - r) - (ly - r) * (x - 0)) * s > 0)
    # The wedge between the lines (below T, between the laterals) against the rest: the
    # broken bonds then follow the two segments T-L.
    wedge = ~sides[0] & ~sides[1]
    assert 0.1 < grain.volume[wedge].sum() / grain.volume.sum() < 0.9
    assert jc.classify_pattern(grain, crossing(grain, wedge), alpha) == "inverted Y"
    # A horizontal cut is neither.
    assert jc.classify_pattern(grain, crossing(grain, y > 0.1), alpha) == "other"


def test_empty_crack_surface_is_a_valid_file(grain, tmp_path):
    import xml.etree.ElementTree as ET

    from jaxcrush.io.export import write_mesh

    none = np.full(grain.n_faces, -1)
    write_mesh(tmp_path / "crack.vtu", jc.crack_surface(grain, none, none, 0.1), binary=False)
    piece = ET.parse(tmp_path / "crack.vtu").getroot().find(".//Piece")
    assert piece.get("NumberOfCells") == "0"
