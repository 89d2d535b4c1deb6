"""Vectorised convex-polygon operations on padded arrays (host side, numpy).

A batch of ``m`` convex polygons is stored as ``points [m, k, 3]`` with ``count [m]`` valid
vertices in order; slots ``>= count`` are padding and are never read as data.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


def ccw_order(points: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Indices that sort coplanar ``points [k, 3]`` counter-clockwise about ``normal [3]``."""
    c = points.mean(axis=0)
    e1, e2 = plane_basis(normal[None])
    return np.argsort(np.arctan2((points - c) @ e2[0], (points - c) @ e1[0]))


def merge_close(points: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge points closer than ``tol`` (transitively).

    Returns ``(keep [u], inverse [n])``: ``points[keep]`` are the representatives and
    ``points[keep][inverse]`` approximates ``points``.
    """
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    _, keep, inverse = np.unique(label, return_index=True, return_inverse=True)
    return keep, inverse


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``e1, e2 [m, 3]`` with ``(e1, e2, normal)`` right-handed."""
    normal = np.asarray(normal, dtype=float)
    # Cross with the coordinate axis least aligned with the normal: never degenerate.
    axis = np.eye(3)[np.argmin(np.abs(normal), axis=1)]
    e1 = np.cross(normal, axis)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(normal, e1)


def valid_mask(count: np.ndarray, k: int) -> np.ndarray:
    """``[m, k]`` bool: slot ``j`` of polygon ``i`` holds a vertex."""
    return np.arange(k)[None, :] < count[:, None]


def compact(points: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Move the kept slots ``keep [m, k]`` of ``points [m, k, 3]`` to the front, in order."""
    order = np.argsort(~keep, axis=1, kind="stable")
    count = keep.sum(axis=1)
    width = max(int(count.max(initial=0)), 1)
    order = order[:, :width]
    return np.take_along_axis(points, order[:, :, None], axis=1), count


def sort_ccw(points: np.ndarray, count: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Order each polygon's vertices counter-clockwise about its ``normal [m, 3]``.

    The vertices must be coplanar and in convex position (any order).
    """
    mask = valid_mask(count, points.shape[1])
    centre = np.where(mask[:, :, None], points, 0).sum(axis=1) / np.maximum(count, 1)[:, None]
    e1, e2 = plane_basis(normal)
    rel = points - centre[:, None, :]
    angle = np.arctan2(np.einsum("mkd,md->mk", rel, e2), np.einsum("mkd,md->mk", rel, e1))
    angle = np.where(mask, angle, np.inf)
    order = np.argsort(angle, axis=1, kind="stable")
    return np.take_along_axis(points, order[:, :, None], axis=1)


def clip(points, count, normal, offset):
    """Clip polygons to the half-spaces ``normal [m, 3] . x <= offset [m]`` (Sutherland-Hodgman).

    Returns ``(points [m, k', 3], count [m])``; an emptied polygon has count 0.
    """
    m, k, _ = points.shape
    mask = valid_mask(count, k)
    d = np.einsum("mkd,md->mk", points, normal) - offset[:, None]
    nxt = (np.arange(k)[None, :] + 1) % np.maximum(count, 1)[:, None]
    p_next = np.take_along_axis(points, nxt[:, :, None], axis=1)
    d_next = np.take_along_axis(d, nxt, axis=1)
    inside, inside_next = d <= 0, d_next <= 0
    cross = mask & (inside != inside_next)
    # Interpolate from the inside end so that both faces sharing an edge get the same point.
    p_in = np.where(inside[:, :, None], points, p_next)
    p_out = np.where(inside[:, :, None], p_next, points)
    d_in = np.where(inside, d, d_next)
    d_out = np.where(inside, d_next, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(cross, d_in / (d_in - d_out), 0.0)
    hit = p_in + t[:, :, None] * (p_out - p_in)
    both = np.stack([points, hit], axis=2).reshape(m, 2 * k, 3)
    keep = np.stack([mask & inside, cross], axis=2).reshape(m, 2 * k)
    return compact(both, keep)


def drop_repeats(points: np.ndarray, count: np.ndarray, tol: float):
    """Remove vertices within ``tol`` of their predecessor (cyclically)."""
    k = points.shape[1]
    mask = valid_mask(count, k)
    prev = (np.arange(k)[None, :] - 1) % np.maximum(count, 1)[:, None]
    p_prev = np.take_along_axis(points, prev[:, :, None], axis=1)
    close = np.linalg.norm(points - p_prev, axis=2) <= tol
    return compact(points, mask & ~close)


def area_centroid(points: np.ndarray, count: np.ndarray):
    """Vector area ``[m, 3]`` (|.| = area, along the counter-clockwise normal) and centroid ``[m, 3]``."""
    k = points.shape[1]
    points = np.where(valid_mask(count, k)[:, :, None], points, 0.0)
    v0 = points[:, :1, :]
    a, b = points[:, 1:-1, :] - v0, points[:, 2:, :] - v0
    tri_ok = (np.arange(1, k - 1)[None, :] + 1) < count[:, None]
    cross = 0.5 * np.cross(a, b) * tri_ok[:, :, None]
    vec = cross.sum(axis=1)
    area = np.linalg.norm(vec, axis=1)
    unit = vec / np.where(area > 0, area, 1.0)[:, None]
    w = np.einsum("mkd,md->mk", cross, unit)
    tri_c = v0 + (a + b) / 3.0
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = (w[:, :, None] * tri_c).sum(axis=1) / w.sum(axis=1)[:, None]
    centroid = np.where(area[:, None] > 0, centroid, points[:, 0, :])
    return vec, centroid


def pad_groups(values: np.ndarray, group: np.ndarray, n_groups: int, fill=np.nan):
    """Scatter rows ``values [n, ...]`` into ``[n_groups, max size, ...]`` by ``group [n]`` (sorted
    or not); returns ``(padded, count [n_groups])``, each group's rows in their input order."""
    order = np.argsort(group, kind="stable")
    g = group[order]
    count = np.bincount(g, minlength=n_groups)
    start = np.r_[0, np.cumsum(count)[:-1]]
    slot = np.arange(len(g)) - start[g]
    width = max(int(count.max(initial=0)), 1)
    out = np.full((n_groups, width) + values.shape[1:], fill, dtype=values.dtype)
    out[g, slot] = values[order]
    return out, count
