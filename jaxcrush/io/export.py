"""Meshes for ParaView: cells as polyhedra, faces as polygons; VTU through meshio, XDMF (with
time series) through ``io.xdmf``."""

from __future__ import annotations

import meshio
import numpy as np

from .xdmf import write_xdmf

__all__ = ["cells_mesh", "faces_mesh", "write_mesh"]


def cells_mesh(tess, displacement=None, rotation=None, cell_data=None) -> meshio.Mesh:
    """The cells as VTK polyhedra, each with its own copy of its vertices.

    Args:
        tess: a ``Tessellation``.
        displacement: optional ``[n_cells, 3]`` displacement of each cell's centroid.
        rotation: optional ``[n_cells, 3, 3]`` rotation matrices about the centroids.
        cell_data: optional ``{name: [n_cells, ...]}`` extra per-cell arrays.

    Per-cell copies keep a rigid cell's vertices together when cells separate, and let
    ``displacement``/``rotation`` move each cell as a rigid body. Cell data: ``cell_id``,
    ``volume`` and whatever ``cell_data`` adds.
    """
    n = tess.n_cells
    points = tess.cell_vertices.copy()
    owner = np.repeat(np.arange(n), np.diff(tess.cell_vertex_offsets))
    if rotation is not None:
        rel = points - tess.centroid[owner]
        points = tess.centroid[owner] + np.einsum("vij,vj->vi", np.asarray(rotation)[owner], rel)
    if displacement is not None:
        points = points + np.asarray(displacement)[owner]
    faces_of = _cell_face_indices(tess)
    n_vert = np.diff(tess.cell_vertex_offsets)
    blocks, order = {}, []
    for c in range(n):
        blocks.setdefault(int(n_vert[c]), []).append(c)
    # Blocks in increasing vertex count: meshio's VTU reader (5.3) assigns the cell data to
    # the blocks in that order whatever the file's order (meshio pull request 1463).
    blocks = dict(sorted(blocks.items()))
    cells = []
    for k, members in blocks.items():
        cells.append((f"polyhedron{k}", [faces_of[c] for c in members]))
        order.extend(members)
    order = np.array(order)
    data = {"cell_id": np.arange(n), "volume": tess.volume}
    data.update(cell_data or {})
    split = np.cumsum([len(m) for m in blocks.values()])[:-1]
    cell_data_blocks = {
        name: np.split(np.asarray(value)[order], split) for name, value in data.items()
    }
    return meshio.Mesh(points, cells, cell_data=cell_data_blocks)


def faces_mesh(tess, faces=None, cell_data=None) -> meshio.Mesh:
    """Interior faces (all, or the index array ``faces``) as polygons: e.g. a crack surface.

    Cell data: ``face_id``, ``area`` and whatever ``cell_data`` (``{name: [len(faces)]}``) adds.
    """
    faces = np.arange(tess.n_faces) if faces is None else np.asarray(faces)
    off = tess.face_vertex_offsets
    counts = off[faces + 1] - off[faces]
    index = np.concatenate([np.arange(off[f], off[f + 1]) for f in faces]) if len(faces) else np.zeros(0, int)
    points = tess.face_vertices[index]
    local = np.r_[0, np.cumsum(counts)]
    blocks = {}
    for i, k in enumerate(counts.tolist()):
        blocks.setdefault(k, []).append(i)
    cells, order = [], []
    for k, members in blocks.items():
        name = {3: "triangle", 4: "quad"}.get(k, "polygon")
        cells.append((name, np.array([np.arange(local[i], local[i + 1]) for i in members])))
        order.extend(members)
    if not cells:  # no faces (nothing broken yet): an empty, still well-formed mesh
        cells = [("triangle", np.zeros((0, 3), int))]
        blocks = {3: []}
    order = np.array(order, dtype=int)
    data = {"face_id": faces, "area": tess.face_area[faces]}
    data.update(cell_data or {})
    split = np.cumsum([len(m) for m in blocks.values()])[:-1]
    return meshio.Mesh(points, cells, cell_data={k: np.split(np.asarray(v)[order], split) for k, v in data.items()})


def write_mesh(path, mesh: meshio.Mesh, **options) -> None:
    """Write ``mesh`` to ``path``, the format from the suffix: ``.xdmf`` (XDMF 3 + HDF5, with
    polygons and polyhedra, see ``write_xdmf``) or any meshio format (e.g. ``.vtu``; ``options``
    go to ``meshio.write``, e.g. ``binary=False`` for a readable VTU)."""
    if str(path).endswith(".xdmf"):
        if options:
            raise ValueError(f"write_mesh: options {sorted(options)} apply to meshio formats, not .xdmf")
        write_xdmf(path, mesh)
    else:
        meshio.write(str(path), mesh, **options)


def _cell_face_indices(tess) -> list[list[np.ndarray]]:
    """For every cell, its faces as arrays of indices into ``tess.cell_vertices``, oriented
    counter-clockwise seen from outside the cell."""
    n = tess.n_cells
    polys, owner, flip = [], [], []
    off = tess.face_vertex_offsets
    for i, (p, q) in enumerate(tess.face_cells.tolist()):
        poly = tess.face_vertices[off[i]:off[i + 1]]
        polys += [poly, poly]
        owner += [p, q]
        flip += [False, True]
    boff = tess.boundary_vertex_offsets
    for i, c in enumerate(tess.boundary_cell.tolist()):
        polys.append(tess.boundary_vertices[boff[i]:boff[i + 1]])
        owner.append(c)
        flip.append(False)
    out = [[] for _ in range(n)]
    coff = tess.cell_vertex_offsets
    for poly, c, f in zip(polys, owner, flip):
        verts = tess.cell_vertices[coff[c]:coff[c + 1]]
        idx = np.argmin(np.linalg.norm(verts[None, :, :] - poly[:, None, :], axis=2), axis=1)
        idx = idx[::-1] if f else idx
        # Merged near-duplicate vertices leave repeats in a face; drop them.
        keep = np.r_[True, idx[1:] != idx[:-1]]
        idx = idx[keep]
        if len(idx) > 1 and idx[0] == idx[-1]:
            idx = idx[:-1]
        if len(idx) >= 3:
            out[c].append(coff[c] + idx)
    return out
