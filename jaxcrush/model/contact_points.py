"""Contact candidates (host side): points on cell-cell faces and cell vertices near walls."""

from __future__ import annotations

import itertools

import numpy as np

from ..grain import polygons as geo

__all__ = ["face_points", "wall_candidates"]


def face_points(tess, points_per_face: int):
    """Contact points of every interior face.

    Rule: ``points_per_face = 4`` keeps the four vertices of the face polygon that enclose the
    largest area (the quadrilateral that best covers the face, hence the largest lever arms
    against relative rotation; LMGC90 keeps the vertices closest to a right-angled
    quadrilateral, which for the near-regular Voronoi faces picks nearly the same points);
    3 the largest triangle; 1 the face centroid; 0 every vertex. Faces with fewer vertices
    keep them all.

    Returns:
        ``(points [n_faces, k, 3], mask [n_faces, k])``: the points of face ``i`` are
        ``points[i][mask[i]]``.
    """
    n_faces = tess.n_faces
    if points_per_face == 1:
        return tess.face_centroid[:, None, :].copy(), np.ones((n_faces, 1), bool)
    off = tess.face_vertex_offsets
    count = np.diff(off)
    group = np.repeat(np.arange(n_faces), count)
    poly, _ = geo.pad_groups(tess.face_vertices, group, n_faces)
    if points_per_face == 0:
        return np.nan_to_num(poly), geo.valid_mask(count, poly.shape[1])
    k = points_per_face
    out = np.zeros((n_faces, k, 3))
    mask = np.zeros((n_faces, k), bool)
    e1, e2 = geo.plane_basis(tess.face_normal)
    for m in np.unique(count):
        faces = np.flatnonzero(count == m)
        if m <= k:
            out[faces, :m] = poly[faces, :m]
            mask[faces, :m] = True
            continue
        combos = np.array(list(itertools.combinations(range(m), k)))  # each in polygon order
        pts = poly[faces, :m]
        x = np.einsum("fvd,fd->fv", pts, e1[faces])
        y = np.einsum("fvd,fd->fv", pts, e2[faces])
        cx, cy = x[:, combos], y[:, combos]  # [f, c, k]
        area = 0.5 * np.abs(np.sum(cx * np.roll(cy, -1, axis=2) - np.roll(cx, -1, axis=2) * cy, axis=2))
        best = combos[np.argmax(area, axis=1)]
        out[faces] = np.take_along_axis(pts, best[:, :, None], axis=1)
        mask[faces] = True
    return out, mask


def wall_candidates(tess, normal: np.ndarray, gap: float, window: float):
    """Cell vertices on the grain's surface within ``window`` of a wall.

    The wall has unit ``normal`` pointing into the grain and touches the domain's support
    plane, shifted away by ``gap``.

    Returns:
        ``(cell [m], point [m, 3], gap0 [m])``: each candidate's cell, position and initial gap.
    """
    normal = np.asarray(normal, dtype=float)
    owner = np.repeat(tess.boundary_cell, np.diff(tess.boundary_vertex_offsets))
    pts = tess.boundary_vertices
    # The wall plane is {x : normal . x = -h}, h the support of the domain in -normal.
    h = tess.domain.support(-normal)
    g = pts @ normal + h
    near = g <= window
    owner, pts, g = owner[near], pts[near], g[near]
    # A vertex shared by several boundary faces of one cell is one candidate.
    key = np.round(pts / (1e-9 * tess.domain.extent)).astype(np.int64)
    _, first = np.unique(np.c_[owner, key], axis=0, return_index=True)
    first = np.sort(first)
    return owner[first], pts[first], np.maximum(g[first], 0.0) + gap
