"""XDMF 3 (light XML + heavy HDF5) for ParaView: polygons and polyhedra, one mesh or a time series.

meshio's XDMF writer has no polygon or polyhedron cells, and Voronoi faces and cells are both,
so this writes a ``Mixed`` topology (XDMF 3, read by ParaView's "Xdmf3" readers) itself.
Element encoding in the ``Mixed`` array (https://xdmf.org/index.php/XDMF_Model_and_Format):
triangle ``4, a, b, c``; quadrilateral ``5, a, b, c, d``; polygon ``3, n, v0..v(n-1)``;
polyhedron ``16, n_faces, then per face n, v0..v(n-1)``. A time series stores the topology and
the points once and the changing cell data once per time, in one HDF5 file beside the ``.xdmf``.
"""

from __future__ import annotations

import os
import pathlib
from xml.sax.saxutils import quoteattr

import h5py
import meshio
import numpy as np

__all__ = ["write_xdmf"]

_TRIANGLE, _QUAD, _POLYGON, _POLYHEDRON = 4, 5, 3, 16


def write_xdmf(path, mesh: meshio.Mesh, times=None, cell_data_series=None) -> None:
    """Write ``mesh`` to ``path`` (``.xdmf``) and its arrays to ``path`` with suffix ``.h5``.

    Args:
        path: the ``.xdmf`` file.
        mesh: a ``meshio.Mesh`` with blocks ``triangle``, ``quad``, ``polygon`` and/or
            ``polyhedronK`` (a list of faces, each an index array, per cell); its point and
            cell data are written as attributes of every time.
        times: optional ``[n_times]`` increasing times of a temporal collection.
        cell_data_series: with ``times``, ``{name: [n_times, n_cells]}`` cell data that
            changes with time (cells in the mesh's block order).

    Both files are written under temporary names and renamed at the end, so a failure
    leaves any earlier pair intact.
    """
    path = pathlib.Path(path)
    if path.suffix != ".xdmf":
        raise ValueError(f"write_xdmf: {str(path)!r} must end in .xdmf")
    topology, n_elements = _mixed_topology(mesh)
    static = {name: np.concatenate([np.asarray(b) for b in blocks]) for name, blocks in mesh.cell_data.items()}
    series = {name: np.asarray(v) for name, v in (cell_data_series or {}).items()}
    times = None if times is None else np.asarray(times, dtype=float)
    if (times is None) != (not series):
        raise ValueError("write_xdmf: give times and cell_data_series together")
    for name, v in list(static.items()) + [(k, v[0]) for k, v in series.items()]:
        if len(v) != n_elements:
            raise ValueError(f"write_xdmf: cell data {name!r} has {len(v)} rows, the mesh {n_elements} cells")
    for name, v in series.items():
        if len(v) != len(times):
            raise ValueError(f"write_xdmf: cell data series {name!r} has {len(v)} times, times {len(times)}")
    heavy = path.with_suffix(".h5")
    tmp_heavy, tmp_light = heavy.with_name(heavy.name + ".tmp"), path.with_name(path.name + ".tmp")
    with h5py.File(tmp_heavy, "w") as f:
        f["points"] = np.asarray(mesh.points, dtype=float)
        f["topology"] = topology
        for name, v in mesh.point_data.items():
            f[f"point_data/{name}"] = np.asarray(v)
        for name, v in static.items():
            f[f"cell_data/{name}"] = v
        for name, v in series.items():
            for i, row in enumerate(v):
                f[f"cell_data_series/{name}/{i}"] = row
    ref = heavy.name

    def item(dataset, shape, dtype):
        kind, size = ("Int", dtype.itemsize) if dtype.kind in "iub" else ("Float", dtype.itemsize)
        return (f'<DataItem Dimensions="{" ".join(map(str, shape))}" NumberType="{kind}" Precision="{size}" '
                f'Format="HDF">{ref}:/{dataset}</DataItem>')

    def attribute(name, center, dataset, value):
        value = np.asarray(value)
        shape = value.shape
        kind = {1: "Scalar", 2: "Vector" if shape[-1] == 3 else "Matrix"}.get(len(shape), "Tensor")
        return (f"<Attribute Name={quoteattr(name)} AttributeType=\"{kind}\" Center=\"{center}\">"
                + item(dataset, shape, value.dtype) + "</Attribute>")

    def grid(name, time_index=None):
        parts = [f"<Grid Name={quoteattr(name)} GridType=\"Uniform\">"]
        if time_index is not None:
            parts.append(f'<Time Value="{times[time_index]:.17g}"/>')
        parts.append(f'<Topology TopologyType="Mixed" NumberOfElements="{n_elements}">'
                     + item("topology", topology.shape, topology.dtype) + "</Topology>")
        parts.append('<Geometry GeometryType="XYZ">' + item("points", mesh.points.shape, np.dtype(float))
                     + "</Geometry>")
        parts += [attribute(k, "Node", f"point_data/{k}", v) for k, v in mesh.point_data.items()]
        parts += [attribute(k, "Cell", f"cell_data/{k}", v) for k, v in static.items()]
        if time_index is not None:
            parts += [attribute(k, "Cell", f"cell_data_series/{k}/{time_index}", v[time_index])
                      for k, v in series.items()]
        parts.append("</Grid>")
        return "".join(parts)

    stem = path.stem
    if times is None:
        body = grid(stem)
    else:
        body = (f"<Grid Name={quoteattr(stem)} GridType=\"Collection\" CollectionType=\"Temporal\">"
                + "\n".join(grid(f"{stem}_{i}", i) for i in range(len(times))) + "</Grid>")
    tmp_light.write_text('<?xml version="1.0"?>\n<Xdmf Version="3.0">\n<Domain>\n' + body + "\n</Domain>\n</Xdmf>\n")
    os.replace(tmp_heavy, heavy)
    os.replace(tmp_light, path)


def _mixed_topology(mesh: meshio.Mesh) -> tuple[np.ndarray, int]:
    """The ``Mixed`` connectivity array of ``mesh``'s blocks, in block order, and its element count."""
    out, n = [], 0
    for block in mesh.cells:
        data = block.data
        if block.type == "triangle" or block.type == "quad":
            data = np.asarray(data, dtype=np.int64)
            code = _TRIANGLE if block.type == "triangle" else _QUAD
            out.append(np.column_stack([np.full(len(data), code), data]).ravel())
            n += len(data)
        elif block.type == "polygon":
            data = np.asarray(data, dtype=np.int64)
            out.append(np.column_stack([np.full(len(data), _POLYGON), np.full(len(data), data.shape[1]),
                                        data]).ravel())
            n += len(data)
        elif block.type.startswith("polyhedron"):
            for faces in data:
                parts = [[_POLYHEDRON, len(faces)]]
                parts += [[len(face), *np.asarray(face).tolist()] for face in faces]
                out.append(np.concatenate([np.asarray(p, dtype=np.int64) for p in parts]))
            n += len(data)
        else:
            raise ValueError(f"write_xdmf: cell type {block.type!r} is not written; allowed: triangle, quad, "
                             "polygon, polyhedronK")
    return (np.concatenate(out) if out else np.zeros(0, np.int64)), n
