import xml.etree.ElementTree as ET

import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush.cli import main
from jaxcrush.io.export import cells_mesh, faces_mesh, write_mesh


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
    write_mesh(path, mesh, binary=False)
    n, types, arrays = read_vtu(path)
    assert n == 60 and np.all(types == 42)
    assert sorted(arrays["cell_id"]) == list(range(60))
    order = arrays["cell_id"].astype(int)
    np.testing.assert_allclose(arrays["volume"], t.volume[order], rtol=1e-6)


def _polygon_area(face, points):
    p = points[face]
    return 0.5 * np.linalg.norm(np.sum(np.cross(p, np.roll(p, -1, axis=0)), axis=0))


def test_meshio_reads_the_vtu_files_back(tmp_path):
    """meshio (the library users reach for) reads both VTU files, with each cell's data on the
    right polyhedron or polygon (5.3 reorders blocks by size: the writer must agree)."""
    import meshio

    t = jc.tessellate_cylinder(200, seed=1)
    write_mesh(tmp_path / "c.vtu", cells_mesh(t))
    m = meshio.read(tmp_path / "c.vtu")
    ids = np.concatenate(m.cell_data["cell_id"]).astype(int)
    assert sorted(ids) == list(range(200))
    volumes = np.concatenate([[_polyhedron_volume(m.points, c) for c in b.data] for b in m.cells])
    np.testing.assert_allclose(volumes, t.volume[ids], rtol=1e-9)
    sel = np.arange(0, t.n_faces, 7)
    write_mesh(tmp_path / "f.vtu", faces_mesh(t, sel))
    m = meshio.read(tmp_path / "f.vtu")
    ids = np.concatenate(m.cell_data["face_id"]).astype(int)
    assert sorted(ids) == sorted(sel)
    areas = np.concatenate([[_polygon_area(f, m.points) for f in b.data] for b in m.cells])
    np.testing.assert_allclose(areas, t.face_area[ids], rtol=1e-9)


def test_rigid_motion_moves_vertices():
    t = jc.tessellate_cylinder(20, seed=2)
    shift = np.tile([0.1, 0.0, 0.0], (20, 1))
    m0, m1 = cells_mesh(t), cells_mesh(t, displacement=shift)
    np.testing.assert_allclose(m1.points - m0.points, np.tile([0.1, 0, 0], (len(m0.points), 1)))


def test_faces_vtu(tmp_path):
    t = jc.tessellate_cylinder(40, seed=2)
    sel = np.arange(0, t.n_faces, 3)
    write_mesh(tmp_path / "f.vtu", faces_mesh(t, sel), binary=False)
    n, _, arrays = read_vtu(tmp_path / "f.vtu")
    assert n == len(sel)
    assert sorted(arrays["face_id"].astype(int)) == sorted(sel.tolist())


def test_cli_run_writes_curve_figure_and_meshes(tmp_path, capsys):
    assert main(["run", "--cells", "40", "--max-displacement", "1e-3", "--quiet", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Fmax = " in out
    curve = np.loadtxt(tmp_path / "curve.csv", delimiter=",", skiprows=1)
    header = (tmp_path / "curve.csv").read_text().splitlines()[0].split(",")
    assert header[-5:] == ["time", "kinetic_energy", "elastic_energy", "dissipated_energy", "work"]
    assert curve.shape[1] == 1 + 2 + 2 + 3 + 1 + 4 and curve[-1, 0] == pytest.approx(1e-3, rel=0.05)
    for name in ("force_displacement.png", "broken_bonds.png", "cells.vtu", "crack.vtu"):
        assert (tmp_path / name).stat().st_size > 0
    # The store holds the same run; the checkpoint is gone once it is written.
    from jaxcrush.io.store import read_store

    attrs, members = read_store(tmp_path / "results.h5")
    assert attrs["config"]["cells"] == 40 and list(members) == ["m00000"]
    np.testing.assert_array_equal(members["m00000"].series["top_displacement"], curve[:, 0])
    np.testing.assert_array_equal(members["m00000"].series["time"], curve[:, header.index("time")])
    assert not (tmp_path / "run.ckpt.h5").exists()


def test_cli_bad_input_is_a_clear_error(tmp_path, capsys):
    assert main(["run", "--cells", "1", "--out", str(tmp_path)]) == 2
    assert "n_cells must be an integer >= 2" in capsys.readouterr().err


def _polyhedron_volume(points, faces):
    """Divergence theorem over the fan triangles of outward-oriented faces."""
    v = 0.0
    for f in faces:
        p = points[f]
        v += sum(np.dot(p[0], np.cross(p[i], p[i + 1])) for i in range(1, len(p) - 1))
    return v / 6.0


def test_xdmf_cells_are_closed_polyhedra_of_the_cell_volumes(tmp_path):
    """The polyhedra read back (a reader written from the XDMF description) enclose each
    cell's tessellation volume, also after a rigid motion of every cell."""
    from scipy.spatial.transform import Rotation

    from _xdmf_reader import read_xdmf

    t = jc.tessellate_cylinder(30, seed=4)
    rng = np.random.default_rng(0)
    rotation = Rotation.from_rotvec(rng.normal(scale=0.3, size=(30, 3))).as_matrix()
    displacement = rng.normal(scale=0.1, size=(30, 3))
    write_mesh(tmp_path / "c.xdmf", cells_mesh(t, displacement, rotation, cell_data={"displacement": displacement}))
    [(time, points, elements, attrs)] = read_xdmf(tmp_path / "c.xdmf")
    assert time is None and len(elements) == 30 and all(kind == "polyhedron" for kind, _ in elements)
    ids = attrs["cell_id"]
    volume = np.array([_polyhedron_volume(points, faces) for _, faces in elements])
    np.testing.assert_allclose(volume, t.volume[ids], rtol=1e-9)
    np.testing.assert_allclose(attrs["displacement"], displacement[ids])


def test_xdmf_faces_are_the_tessellation_polygons(tmp_path):
    from _xdmf_reader import read_xdmf

    t = jc.tessellate_cylinder(40, seed=2)
    sel = np.arange(1, t.n_faces, 2)
    write_mesh(tmp_path / "f.xdmf", faces_mesh(t, sel))
    [(_, points, elements, attrs)] = read_xdmf(tmp_path / "f.xdmf")
    assert sorted(attrs["face_id"].tolist()) == sel.tolist()
    off = t.face_vertex_offsets
    assert {len(ids) for _, ids in elements} >= {3, 4, 5}  # triangles, quads and general polygons
    for (kind, ids), f in zip(elements, attrs["face_id"]):
        assert kind == "polygon"
        np.testing.assert_array_equal(points[ids], t.face_vertices[off[f]:off[f + 1]])
    np.testing.assert_allclose(attrs["area"], t.face_area[attrs["face_id"]])


def test_xdmf_time_series_reads_in_meshio(tmp_path):
    """meshio reads XDMF time series of triangles and quads (not polygons): ours round-trips."""
    import meshio

    from jaxcrush.io.xdmf import write_xdmf

    rng = np.random.default_rng(1)
    mesh = meshio.Mesh(rng.random((6, 3)), [("triangle", np.array([[0, 1, 2], [2, 3, 4]])),
                                            ("quad", np.array([[0, 1, 4, 5]]))],
                       cell_data={"id": [np.array([7, 8]), np.array([9])]})
    flags = np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1]], dtype=np.int8)
    write_xdmf(tmp_path / "s.xdmf", mesh, times=[0.0, 0.5, 2.0], cell_data_series={"broken": flags})
    with meshio.xdmf.TimeSeriesReader(tmp_path / "s.xdmf") as reader:
        points, cells = reader.read_points_cells()
        np.testing.assert_array_equal(points, mesh.points)
        assert [c.type for c in cells] == ["triangle", "quad"]
        np.testing.assert_array_equal(cells[1].data, [[0, 1, 4, 5]])
        for k, t in enumerate([0.0, 0.5, 2.0]):
            time, _, data = reader.read_data(k)
            assert time == t
            np.testing.assert_array_equal(np.concatenate(data["broken"]), flags[k])
            np.testing.assert_array_equal(np.concatenate(data["id"]), [7, 8, 9])
    with pytest.raises(ValueError, match="has 2 rows, the mesh 3 cells"):
        write_xdmf(tmp_path / "bad.xdmf", mesh, times=[0.0], cell_data_series={"broken": flags[:1, :2]})
    assert not (tmp_path / "bad.h5").exists()
