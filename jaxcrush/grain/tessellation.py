"""Voronoi tessellation of seed points clipped to a convex domain (host side, numpy/scipy).

Method: one qhull Voronoi diagram of the seeds plus a far shell of ghost points (so every
real cell is bounded), then every face between two seeds is clipped to the domain by
vectorised Sutherland-Hodgman, and the boundary faces are assembled from the clipped
faces' vertices on each domain facet plus the domain corners. No per-cell Python loop.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import Voronoi, cKDTree

from . import polygons as geo
from .domain import Polytope, Prism
from .seeds import random_seeds

__all__ = ["Tessellation", "tessellate", "tessellate_cylinder"]

# Tolerances, relative to the domain extent: points on a plane, repeated vertices.
_ON_PLANE = 1e-11
_REPEAT = 1e-11
# Seeds closer than this (relative) are refused as duplicates.
_DUPLICATE = 1e-10
# Faces with area below this (relative to extent^2) are degenerate and dropped.
_MIN_AREA = 1e-22
# Peak memory of a tessellation per cell, with a margin: 27-33 KiB measured at N = 5000-20000
# (peak resident size less that of the imported package).
_BYTES_PER_CELL = 40 * 1024


@dataclasses.dataclass(frozen=True, eq=False)
class Tessellation:
    """Cells, interior faces (future bonds) and boundary faces of a clipped Voronoi tessellation.

    Ragged polygons are stored flat: the vertices of interior face ``i`` are
    ``face_vertices[face_vertex_offsets[i]:face_vertex_offsets[i + 1]]``, counter-clockwise
    about ``face_normal[i]``; boundary faces likewise, counter-clockwise about the facet's
    outward normal; cell vertices likewise with ``cell_vertex_offsets``. Mass properties are
    for unit density.

    Attributes:
        domain: the clipping ``Polytope``.
        seeds: ``[n_cells, 3]`` generating points.
        volume: ``[n_cells]`` cell volumes.
        centroid: ``[n_cells, 3]`` cell centres of mass.
        inertia: ``[n_cells, 3, 3]`` inertia tensors about the centroids.
        cell_vertices: ``[n_cell_vertices, 3]``; ``cell_vertex_offsets``: ``[n_cells + 1]``.
        face_cells: ``[n_faces, 2]`` the two cells ``p < q`` sharing the face.
        face_area: ``[n_faces]``.
        face_normal: ``[n_faces, 3]`` unit normal from p to q (along ``seeds[q] - seeds[p]``).
        face_centroid: ``[n_faces, 3]``.
        face_vertices: ``[n_face_vertices, 3]``; ``face_vertex_offsets``: ``[n_faces + 1]``.
        boundary_cell: ``[n_boundary]`` the cell owning each boundary face.
        boundary_facet: ``[n_boundary]`` the domain facet it lies on.
        boundary_area: ``[n_boundary]``; ``boundary_centroid``: ``[n_boundary, 3]``.
        boundary_vertices: ``[n_boundary_vertices, 3]``; ``boundary_vertex_offsets``: ``[n_boundary + 1]``.
    """

    domain: Polytope
    seeds: np.ndarray
    volume: np.ndarray
    centroid: np.ndarray
    inertia: np.ndarray
    cell_vertices: np.ndarray
    cell_vertex_offsets: np.ndarray
    face_cells: np.ndarray
    face_area: np.ndarray
    face_normal: np.ndarray
    face_centroid: np.ndarray
    face_vertices: np.ndarray
    face_vertex_offsets: np.ndarray
    boundary_cell: np.ndarray
    boundary_facet: np.ndarray
    boundary_area: np.ndarray
    boundary_centroid: np.ndarray
    boundary_vertices: np.ndarray
    boundary_vertex_offsets: np.ndarray

    @property
    def n_cells(self) -> int:
        return self.seeds.shape[0]

    @property
    def n_faces(self) -> int:
        return self.face_cells.shape[0]

    def cell_polygon_vertices(self, c: int) -> np.ndarray:
        """``[k, 3]`` vertices of cell ``c``."""
        o = self.cell_vertex_offsets
        return self.cell_vertices[o[c]:o[c + 1]]

    def neighbours(self) -> list[set[int]]:
        """The face-sharing neighbours of every cell."""
        out = [set() for _ in range(self.n_cells)]
        for p, q in self.face_cells.tolist():
            out[p].add(q)
            out[q].add(p)
        return out

    def stats(self) -> dict:
        """Summary numbers (counts, means, extremes) for a quick look at a tessellation."""
        l0 = np.linalg.norm(self.seeds[self.face_cells[:, 1]] - self.seeds[self.face_cells[:, 0]], axis=1)
        faces_per_cell = np.bincount(self.face_cells.ravel(), minlength=self.n_cells)
        return {
            "n_cells": self.n_cells,
            "n_faces": self.n_faces,
            "n_boundary_faces": int(self.boundary_cell.shape[0]),
            "volume": float(self.volume.sum()),
            "domain_volume": float(self.domain.volume),
            "faces_per_cell": float(faces_per_cell.mean()),
            "vertices_per_face": float(np.diff(self.face_vertex_offsets).mean()),
            "min_face_area": float(self.face_area.min()),
            "min_bond_length": float(l0.min()),
            "min_cell_volume": float(self.volume.min()),
            "max_cell_volume": float(self.volume.max()),
        }


def tessellate(seeds: np.ndarray, domain: Polytope) -> Tessellation:
    """The Voronoi cells of ``seeds [n_cells, 3]`` clipped to the convex ``domain``.

    Raises:
        ValueError: more seeds than the available memory can tessellate, fewer than 2 seeds,
            a wrong shape, non-finite seeds, seeds outside the domain, or duplicate seeds
            (closer than 1e-10 times the domain extent).
    """
    if not isinstance(domain, Polytope):
        raise ValueError(f"domain must be a Polytope (Prism, Box, ...), got {type(domain).__name__}")
    check_memory(len(seeds))
    seeds = _check_seeds(seeds, domain)
    n = len(seeds)
    scale = domain.extent
    on_tol, rep_tol = _ON_PLANE * scale, _REPEAT * scale

    points, count, cells = _voronoi_faces(seeds, domain)
    normal = seeds[cells[:, 1]] - seeds[cells[:, 0]]
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    points = geo.sort_ccw(points, count, normal)
    points, count, pairs = _clip_to_domain(points, count, domain, on_tol)
    points, count = geo.drop_repeats(points, count, rep_tol)

    b_points, b_count, b_cell, b_facet = _boundary_faces(
        points, count, cells, pairs, seeds, domain, on_tol, rep_tol
    )

    vec, centroid = geo.area_centroid(points, count)
    area = np.einsum("md,md->m", vec, normal)
    keep = (count >= 3) & (area > _MIN_AREA * scale**2)
    points, count, cells, normal, area, centroid = (
        points[keep], count[keep], cells[keep], normal[keep], area[keep], centroid[keep]
    )
    b_vec, b_centroid = geo.area_centroid(b_points, b_count)
    b_area = np.einsum("md,md->m", b_vec, domain.normals[b_facet])
    b_keep = (b_count >= 3) & (b_area > _MIN_AREA * scale**2)
    b_points, b_count, b_cell, b_facet, b_area, b_centroid = (
        b_points[b_keep], b_count[b_keep], b_cell[b_keep], b_facet[b_keep], b_area[b_keep],
        b_centroid[b_keep],
    )

    # Every cell seen as a list of oriented polygons: interior faces twice, boundary once.
    width = max(points.shape[1], b_points.shape[1])
    all_points = np.concatenate([_widen(points, width), _widen(points, width), _widen(b_points, width)])
    all_count = np.concatenate([count, count, b_count])
    owner = np.concatenate([cells[:, 0], cells[:, 1], b_cell])
    sign = np.concatenate([np.ones(len(count)), -np.ones(len(count)), np.ones(len(b_count))])
    volume, centre, inertia = _mass_properties(all_points, all_count, owner, sign, seeds)
    cell_vertices, cell_offsets = _cell_vertices(all_points, all_count, owner, n, rep_tol)

    empty = np.flatnonzero(volume <= 0)
    if len(empty):
        raise ValueError(f"cells {empty[:10].tolist()} have no volume: are the seeds degenerate?")
    return Tessellation(
        domain=domain,
        seeds=seeds,
        volume=volume,
        centroid=centre,
        inertia=inertia,
        cell_vertices=cell_vertices,
        cell_vertex_offsets=cell_offsets,
        face_cells=cells,
        face_area=area,
        face_normal=normal,
        face_centroid=centroid,
        face_vertices=_flatten(points, count),
        face_vertex_offsets=np.r_[0, np.cumsum(count)],
        boundary_cell=b_cell,
        boundary_facet=b_facet,
        boundary_area=b_area,
        boundary_centroid=b_centroid,
        boundary_vertices=_flatten(b_points, b_count),
        boundary_vertex_offsets=np.r_[0, np.cumsum(b_count)],
    )


def tessellate_cylinder(n_cells: int, seed: int = 0, *, diameter: float = 1.0, thickness: float = 0.5,
                        n_sides: int = 290, min_distance: float | None = None) -> Tessellation:
    """The paper's grain: ``n_cells`` uniform random seeds in a ``Prism`` and their Voronoi cells."""
    domain = Prism(diameter=diameter, thickness=thickness, n_sides=n_sides)
    if isinstance(n_cells, (int, np.integer)) and not isinstance(n_cells, bool):
        check_memory(int(n_cells))
    return tessellate(random_seeds(domain, n_cells, seed, min_distance), domain)


def check_memory(n_cells: int) -> None:
    """Refuse a tessellation of ``n_cells`` that would need more memory than is available."""
    available = available_memory()
    need = n_cells * _BYTES_PER_CELL
    if available is not None and need > available:
        raise ValueError(f"n_cells={n_cells} needs about {need / 2**30:.1f} GiB to tessellate "
                         f"(~{_BYTES_PER_CELL // 1024} KiB per cell), more than the {available / 2**30:.1f} GiB "
                         f"available: n_cells must be <= {available // _BYTES_PER_CELL}")


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``; None elsewhere)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def _check_seeds(seeds, domain: Polytope) -> np.ndarray:
    seeds = np.array(seeds, dtype=float)
    if seeds.ndim != 2 or seeds.shape[1] != 3:
        raise ValueError(f"seeds must have shape [n_cells, 3], got {seeds.shape}")
    if seeds.shape[0] < 2:
        raise ValueError(f"need at least 2 seeds (n_cells >= 2), got {seeds.shape[0]}")
    bad = np.flatnonzero(~np.all(np.isfinite(seeds), axis=1))
    if len(bad):
        raise ValueError(f"seeds must be finite; seed {bad[0]} is {seeds[bad[0]].tolist()}")
    dist = domain.signed_distance(seeds).max(axis=1)
    outside = np.flatnonzero(dist > _ON_PLANE * domain.extent)
    if len(outside):
        i = outside[0]
        raise ValueError(
            f"{len(outside)} seeds lie outside the domain; seed {i} at {seeds[i].tolist()} is "
            f"{dist[i]:.3g} outside (allowed: inside or on the boundary)"
        )
    pairs = cKDTree(seeds).query_pairs(_DUPLICATE * domain.extent, output_type="ndarray")
    if len(pairs):
        i, j = sorted(pairs[0].tolist())
        raise ValueError(
            f"duplicate seeds: {i} and {j} are both at {seeds[i].tolist()} "
            f"({len(pairs)} pairs closer than {_DUPLICATE:g} x the domain extent)"
        )
    return seeds


def _ghosts(domain: Polytope) -> np.ndarray:
    """A shell of points far enough out that no ghost is nearest to any point of the domain,
    and dense enough that every seed lies inside their convex hull (bounded real cells)."""
    lo, hi = domain.bounds
    centre = 0.5 * (lo + hi)
    # Inside the domain, the nearest seed is at most `extent` away; a ghost at least
    # 3 * extent - extent / 2.
    radius = 3.0 * domain.extent
    k = 96
    i = np.arange(k) + 0.5
    z = 1 - 2 * i / k
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z * z)
    # A deterministic radial jitter keeps the ghosts off a common sphere (a degenerate input).
    jitter = 1 + 0.01 * np.sin(12.9898 * i) ** 2
    return centre + radius * jitter[:, None] * np.c_[r * np.cos(phi), r * np.sin(phi), z]


def _voronoi_faces(seeds: np.ndarray, domain: Polytope):
    """Faces between two seeds of the Voronoi diagram of seeds + ghosts.

    Returns ``points [m, k, 3]`` (unordered), ``count [m]`` and ``cells [m, 2]`` (p < q).
    """
    n = len(seeds)
    vor = Voronoi(np.concatenate([seeds, _ghosts(domain)]))
    ridge_points = vor.ridge_points
    real = np.flatnonzero((ridge_points < n).all(axis=1))
    ridges = [vor.ridge_vertices[i] for i in real]
    count = np.fromiter(map(len, ridges), dtype=np.int64, count=len(ridges))
    flat = np.fromiter((v for r in ridges for v in r), dtype=np.int64, count=int(count.sum()))
    if np.any(flat < 0):
        raise RuntimeError("a real Voronoi cell is unbounded: the ghost shell failed")
    group = np.repeat(np.arange(len(ridges)), count)
    points, count = geo.pad_groups(vor.vertices[flat], group, len(ridges))
    cells = np.sort(ridge_points[real], axis=1)
    return points, count, cells


def _clip_to_domain(points, count, domain: Polytope, on_tol: float):
    """Clip every face to the domain.

    Returns the clipped ``points, count`` and ``pairs [n_pairs, 2]`` (face, facet): the
    facets each face was clipped by or touches (where its boundary-face edges lie).
    """
    m, k, _ = points.shape
    mask = geo.valid_mask(count, k)
    face_of = np.broadcast_to(np.arange(m)[:, None], (m, k))[mask]
    verts = points[mask]
    # Sparse (vertex, facet) incidences beyond or on a facet, computed in chunks.
    rows, cols, far = [], [], []
    chunk = max(1, 4_000_000 // domain.n_facets)
    for s in range(0, len(verts), chunk):
        d = domain.signed_distance(verts[s:s + chunk])
        r, c = np.nonzero(d > -on_tol)
        rows.append(r + s)
        cols.append(c)
        far.append(d[r, c] > on_tol)
    rows, cols, far = np.concatenate(rows), np.concatenate(cols), np.concatenate(far)
    key = face_of[rows] * domain.n_facets + cols
    uniq, inv = np.unique(key, return_inverse=True)
    n_far = np.bincount(inv, weights=far, minlength=len(uniq))
    pair_face, pair_facet = uniq // domain.n_facets, uniq % domain.n_facets
    # A face with every vertex beyond one facet is outside the domain.
    outside = np.zeros(m, bool)
    outside[pair_face[n_far == count[pair_face]]] = True
    count = np.where(outside, 0, count)
    live = ~outside[pair_face]
    pair_face, pair_facet = pair_face[live], pair_facet[live]
    rank = np.arange(len(pair_face)) - np.searchsorted(pair_face, pair_face)
    for r in range(int(rank.max(initial=-1)) + 1):
        sel = rank == r
        f, g = pair_face[sel], pair_facet[sel]
        clipped, c = geo.clip(points[f], count[f], domain.normals[g], domain.offsets[g])
        width = max(points.shape[1], clipped.shape[1])
        points = _widen(points, width)
        points[f] = _widen(clipped, width)
        count[f] = c
    return points, count, np.c_[pair_face, pair_facet]


def _boundary_faces(points, count, cells, pairs, seeds, domain: Polytope, on_tol, rep_tol):
    """Polygons where cells meet domain facets.

    Their vertices are the clipped faces' vertices on the facet (for both cells of the face)
    and the domain corners inside the cell; ordered counter-clockwise about the facet normal.
    """
    n_f = domain.n_facets
    face, facet = pairs[:, 0], pairs[:, 1]
    face_pts = points[face]
    dist = np.einsum("mkd,md->mk", face_pts, domain.normals[facet]) - domain.offsets[facet][:, None]
    on = geo.valid_mask(count[face], points.shape[1]) & (np.abs(dist) <= on_tol)
    pi, slot = np.nonzero(on)
    verts = face_pts[pi, slot]
    cell_a, cell_b, fac = cells[face[pi], 0], cells[face[pi], 1], facet[pi]
    # Domain corners belong to the nearest seed(s) (all of them on a tie).
    corner_cells, corner_ids = _corner_owners(seeds, domain.vertices, on_tol)
    c_cell, c_vert, c_facet = [], [], []
    fv_index, fv_off = domain.facet_vertex_index, domain.facet_vertex_offsets
    facet_of_slot = np.repeat(np.arange(n_f), np.diff(fv_off))
    for corner, cell in zip(corner_ids, corner_cells):
        for f in facet_of_slot[fv_index == corner]:
            c_cell.append(cell)
            c_vert.append(domain.vertices[corner])
            c_facet.append(f)
    owner = np.concatenate([cell_a, cell_b, np.array(c_cell, dtype=np.int64)])
    on_facet = np.concatenate([fac, fac, np.array(c_facet, dtype=np.int64)])
    allv = np.concatenate([verts, verts, np.array(c_vert, dtype=float).reshape(-1, 3)])
    key = owner * n_f + on_facet
    uniq, group = np.unique(key, return_inverse=True)
    b_points, b_count = geo.pad_groups(allv, group, len(uniq))
    b_cell, b_facet = uniq // n_f, uniq % n_f
    b_points = geo.sort_ccw(b_points, b_count, domain.normals[b_facet])
    b_points, b_count = geo.drop_repeats(b_points, b_count, rep_tol)
    return b_points, b_count, b_cell, b_facet


def _corner_owners(seeds, corners, tol):
    """``(cells, corner_ids)``: every (cell, domain corner) pair with the corner in the cell."""
    k = min(8, len(seeds))
    dist, idx = cKDTree(seeds).query(corners, k=k)
    dist, idx = dist.reshape(len(corners), k), idx.reshape(len(corners), k)
    tie = dist <= dist[:, :1] + tol
    corner_ids, j = np.nonzero(tie)
    return idx[corner_ids, j], corner_ids


def _mass_properties(points, count, owner, sign, seeds):
    """Volume ``[n]``, centroid ``[n, 3]`` and inertia about the centroid ``[n, 3, 3]`` of every
    cell, by tetrahedra from the cell's seed to a fan triangulation of each oriented face."""
    n = len(seeds)
    k = points.shape[1]
    tri_ok = (np.arange(1, k - 1)[None, :] + 1) < count[:, None]
    poly, j = np.nonzero(tri_ok)
    ref = seeds[owner[poly]]
    a = points[poly, 0] - ref
    b = points[poly, j + 1] - ref
    c = points[poly, j + 2] - ref
    vol = sign[poly] * np.einsum("md,md->m", a, np.cross(b, c)) / 6.0
    s = a + b + c
    first = vol[:, None] * s / 4.0
    second = (vol / 20.0)[:, None, None] * (
        np.einsum("mi,mj->mij", a, a) + np.einsum("mi,mj->mij", b, b)
        + np.einsum("mi,mj->mij", c, c) + np.einsum("mi,mj->mij", s, s)
    )
    cell = owner[poly]
    volume = np.bincount(cell, weights=vol, minlength=n)
    moment = np.stack([np.bincount(cell, weights=first[:, i], minlength=n) for i in range(3)], axis=1)
    second_sum = np.stack(
        [np.bincount(cell, weights=second[:, i // 3, i % 3], minlength=n) for i in range(9)], axis=1
    ).reshape(n, 3, 3)
    offset = moment / np.where(volume > 0, volume, 1.0)[:, None]
    centroid = seeds + offset
    # Second moment about the centroid, then the inertia tensor tr(J) I - J.
    j_c = second_sum - volume[:, None, None] * np.einsum("ni,nj->nij", offset, offset)
    inertia = np.trace(j_c, axis1=1, axis2=2)[:, None, None] * np.eye(3) - j_c
    return volume, centroid, inertia


def _cell_vertices(points, count, owner, n_cells, tol):
    """The distinct vertices of every cell: ``(vertices [v, 3], offsets [n_cells + 1])``."""
    mask = geo.valid_mask(count, points.shape[1])
    verts = points[mask]
    cell = np.broadcast_to(owner[:, None], mask.shape)[mask]
    key = np.round(verts / (16 * tol)).astype(np.int64)
    order = np.lexsort((key[:, 2], key[:, 1], key[:, 0], cell))
    key, cell, verts = key[order], cell[order], verts[order]
    new = np.r_[True, np.any(key[1:] != key[:-1], axis=1) | (cell[1:] != cell[:-1])]
    verts, cell = verts[new], cell[new]
    return verts, np.r_[0, np.cumsum(np.bincount(cell, minlength=n_cells))]


def _widen(points: np.ndarray, width: int) -> np.ndarray:
    if points.shape[1] >= width:
        return points
    pad = np.full((points.shape[0], width - points.shape[1], 3), np.nan)
    return np.concatenate([points, pad], axis=1)


def _flatten(points: np.ndarray, count: np.ndarray) -> np.ndarray:
    return points[geo.valid_mask(count, points.shape[1])]
