import xml.etree.ElementTree as ET

import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush._cli import main
from jaxcrush._export import cells_mesh, faces_mesh, write_vtu


def read_vtu(path):
    """The VTU's cell count and its cell arrays, read with a plain XML parser."""
    root = ET.parse(path).getroot()
    piece = root.find("UnstructuredGrid/Piece")
    arrays = {}
    for arr in piece.find("CellData"):
        arrays[arr.get("Name")] = np.array(arr.text.split(), dtype=float)
    types = np.array(piece.find("Cells/DataArray[@Name='types']").text.split(), dtype=int)
    return int(piece.get("NumberOfCells")), types, arrays


def test_cells_vtu_has_every_cell_as_a_polyhedron(tmp_path):
    t = jc.tessellate_cylinder(60, seed=2)
    path = tmp_path / "g.vtu"
    mesh = cells_mesh(t)
    # Every polyhedron is closed: each of its edges is used by exactly two of its faces.
    for block in mesh.cells:
        for faces in block.data:
            edges = {}
            for f in faces:
                for a, b in zip(f, np.roll(f, -1)):
                    key = (min(a, b), max(a, b))
                    edges[key] = edges.get(key, 0) + 1
            assert set(edges.values()) == {2}
    write_vtu(path, mesh, binary=False)
    n, types, arrays = read_vtu(path)
    assert n == 60 and np.all(types == 42)
    assert sorted(arrays["cell_id"]) == list(range(60))
    order = arrays["cell_id"].astype(int)
    np.testing.assert_allclose(arrays["volume"], t.volume[order], rtol=1e-6)


def test_rigid_motion_moves_vertices():
    t = jc.tessellate_cylinder(20, seed=2)
    shift = np.tile([0.1, 0.0, 0.0], (20, 1))
    m0, m1 = cells_mesh(t), cells_mesh(t, displacement=shift)
    np.testing.assert_allclose(m1.points - m0.points, np.tile([0.1, 0, 0], (len(m0.points), 1)))


def test_faces_vtu(tmp_path):
    t = jc.tessellate_cylinder(40, seed=2)
    sel = np.arange(0, t.n_faces, 3)
    write_vtu(tmp_path / "f.vtu", faces_mesh(t, sel), binary=False)
    n, _, arrays = read_vtu(tmp_path / "f.vtu")
    assert n == len(sel)
    assert sorted(arrays["face_id"].astype(int)) == sorted(sel.tolist())


def test_cli_run_writes_curve_figure_and_meshes(tmp_path, capsys):
    assert main(["run", "--cells", "40", "--max-displacement", "1e-3", "--quiet", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Fmax = " in out
    curve = np.loadtxt(tmp_path / "curve.csv", delimiter=",", skiprows=1)
    assert curve.shape[1] == 1 + 2 + 2 + 3 and curve[-1, 0] == pytest.approx(1e-3, rel=0.05)
    for name in ("force_displacement.png", "broken_bonds.png", "cells.vtu", "crack.vtu"):
        assert (tmp_path / name).stat().st_size > 0
    # The store holds the same run; the checkpoint is gone once it is written.
    from jaxcrush._store import read_store

    attrs, members = read_store(tmp_path / "results.h5")
    assert attrs["config"]["cells"] == 40 and list(members) == ["m00000"]
    np.testing.assert_array_equal(members["m00000"].series["top_displacement"], curve[:, 0])
    assert not (tmp_path / "run.ckpt.h5").exists()


def test_cli_bad_input_is_a_clear_error(tmp_path, capsys):
    assert main(["run", "--cells", "1", "--out", str(tmp_path)]) == 2
    assert "n_cells must be an integer >= 2" in capsys.readouterr().err
