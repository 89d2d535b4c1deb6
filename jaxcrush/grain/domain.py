"""Convex domains that a grain is cut from: a general polytope, a box and a polygonal prism.

All domains are intersections of half-spaces ``normals @ x <= offsets``. The vertices and
the facet polygons are computed once, on construction, so that the tessellation can clip
cells to the domain and list the boundary faces of every cell.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from .polygons import ccw_order, merge_close

__all__ = ["Polytope", "Box", "Prism"]

# Relative tolerance (times the domain extent) for "a point lies on a plane".
_PLANE_TOL = 1e-10


class Polytope:
    """A bounded convex polytope ``{x : normals @ x <= offsets}``.

    Args:
        normals: ``[n_facets, 3]`` outward normals (any non-zero length; stored unit).
        offsets: ``[n_facets]`` plane offsets, in the units of the normals given.

    Attributes:
        normals: ``[n_facets, 3]`` unit outward normals.
        offsets: ``[n_facets]`` offsets for the unit normals.
        vertices: ``[n_vertices, 3]`` corners of the polytope.
        facet_vertex_index: ``[sum of facet sizes]`` indices into ``vertices``, each facet's
            corners in counter-clockwise order seen from outside, flat.
        facet_vertex_offsets: ``[n_facets + 1]`` where each facet starts in
            ``facet_vertex_index``. A redundant half-space (touching the polytope in less
            than a polygon) has an empty facet.
        volume: the polytope's volume.
        extent: the length of the bounding-box diagonal (the length scale of tolerances).

    Raises:
        ValueError: for non-finite or zero normals, mismatched shapes, an empty set or an
            unbounded one.
    """

    def __init__(self, normals, offsets):
        normals = np.asarray(normals, dtype=float)
        offsets = np.asarray(offsets, dtype=float)
        if normals.ndim != 2 or normals.shape[1] != 3:
            raise ValueError(f"normals must have shape [n_facets, 3], got {normals.shape}")
        if offsets.shape != (normals.shape[0],):
            raise ValueError(
                f"offsets must have shape [{normals.shape[0]}] to match normals, got {offsets.shape}"
            )
        if normals.shape[0] < 4:
            raise ValueError(
                f"a bounded polytope needs at least 4 half-spaces, got {normals.shape[0]}"
            )
        if not (np.all(np.isfinite(normals)) and np.all(np.isfinite(offsets))):
            raise ValueError("normals and offsets must be finite")
        length = np.linalg.norm(normals, axis=1)
        if np.any(length == 0):
            raise ValueError(f"normals must be non-zero; rows {np.flatnonzero(length == 0).tolist()} are zero")
        self.normals = normals / length[:, None]
        self.offsets = offsets / length
        self._check_bounded_and_nonempty()
        self._build_vertices()

    def _check_bounded_and_nonempty(self):
        # Chebyshev centre: the largest ball inside; an empty or flat set has radius <= 0.
        n_f = self.normals.shape[0]
        a_ub = np.c_[self.normals, np.ones(n_f)]
        res = linprog(
            c=[0, 0, 0, -1], A_ub=a_ub, b_ub=self.offsets,
            bounds=[(None, None)] * 3 + [(None, None)], method="highs",
        )
        if res.status == 3:
            raise ValueError("the domain is unbounded: the half-spaces do not enclose a finite volume")
        if res.status != 0 or res.x[3] <= 0:
            raise ValueError("the domain is empty: the half-spaces have no common interior point")
        for axis in range(3):
            for sign in (1.0, -1.0):
                c = np.zeros(3)
                c[axis] = -sign
                r = linprog(c=c, A_ub=self.normals, b_ub=self.offsets,
                            bounds=[(None, None)] * 3, method="highs")
                if r.status == 3:
                    raise ValueError(
                        "the domain is unbounded: the half-spaces do not enclose a finite volume"
                    )
        self._interior_point = res.x[:3]
        self._inradius = res.x[3]

    def _build_vertices(self):
        hs = np.c_[self.normals, -self.offsets]
        raw = HalfspaceIntersection(hs, self._interior_point).intersections
        span = raw.max(axis=0) - raw.min(axis=0)
        self.extent = float(np.linalg.norm(span))
        tol = _PLANE_TOL * self.extent
        # qhull returns one copy of a vertex per triple of planes through it.
        verts = raw[merge_close(raw, 1e3 * tol)[0]]
        # Polish every vertex onto its planes (least squares over the active planes).
        dist = verts @ self.normals.T - self.offsets
        active = np.abs(dist) <= 1e3 * tol
        for i in range(len(verts)):
            a = self.normals[active[i]]
            verts[i] = np.linalg.lstsq(a, self.offsets[active[i]], rcond=None)[0]
        self.vertices = verts
        self.volume = float(ConvexHull(verts).volume)
        dist = verts @ self.normals.T - self.offsets
        on = np.abs(dist) <= 1e3 * tol
        index, offsets = [], [0]
        for f in range(self.normals.shape[0]):
            ids = np.flatnonzero(on[:, f])
            if len(ids) >= 3:
                ids = ids[ccw_order(verts[ids], self.normals[f])]
            else:
                ids = ids[:0]
            index.extend(ids.tolist())
            offsets.append(len(index))
        self.facet_vertex_index = np.array(index, dtype=np.int64)
        self.facet_vertex_offsets = np.array(offsets, dtype=np.int64)

    @property
    def n_facets(self) -> int:
        return self.normals.shape[0]

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo [3], hi [3])``: the axis-aligned bounding box."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def signed_distance(self, points) -> np.ndarray:
        """``[n, n_facets]`` signed distances to the facet planes (positive outside)."""
        points = np.asarray(points, dtype=float)
        return points @ self.normals.T - self.offsets

    def contains(self, points, tol: float = 0.0) -> np.ndarray:
        """``[n]`` bool: the points lie inside or on the boundary (within ``tol`` * extent)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        return np.all(self.signed_distance(points) <= tol * self.extent, axis=1)

    def support(self, direction) -> float:
        """``max_x direction . x`` over the polytope (the distance of the touching plane)."""
        return float(np.max(self.vertices @ np.asarray(direction, dtype=float)))

    def __repr__(self):
        return f"Polytope(n_facets={self.n_facets}, volume={self.volume:.6g})"


class Box(Polytope):
    """The axis-aligned box ``lo <= x <= hi``.

    Facets, in order: x = lo, x = hi, y = lo, y = hi, z = lo, z = hi.
    """

    def __init__(self, lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0)):
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,):
            raise ValueError(f"lo and hi must be 3-vectors, got shapes {lo.shape} and {hi.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"box corners must be finite, got lo={lo.tolist()} hi={hi.tolist()}")
        if np.any(hi <= lo):
            raise ValueError(f"the box is empty: need lo < hi on every axis, got lo={lo.tolist()} hi={hi.tolist()}")
        self.lo, self.hi = lo, hi
        eye = np.eye(3)
        normals = np.stack([-eye[0], eye[0], -eye[1], eye[1], -eye[2], eye[2]])
        offsets = np.array([-lo[0], hi[0], -lo[1], hi[1], -lo[2], hi[2]])
        super().__init__(normals, offsets)

    def __repr__(self):
        return f"Box(lo={self.lo.tolist()}, hi={self.hi.tolist()})"


class Prism(Polytope):
    """A right prism on a regular polygon: the paper's cylindrical grain.

    The axis is z and the prism is centred at the origin (``|z| <= thickness / 2``). The
    polygon is *inscribed* in the circle of radius ``diameter / 2``: its vertices lie on the
    circle at angles ``pi/2 + 2 pi k / n_sides`` from the x axis, so one vertical edge lies
    at ``(0, +d/2)``, where the top wall touches (and, for even ``n_sides``, another at
    ``(0, -d/2)``, where the bottom wall touches). Its volume is the polygon's, smaller than
    the cylinder's by a relative ``1 - sin(2 pi/n) / (2 pi/n)`` (7.8e-5 for n = 290).

    Facets, in order: the ``n_sides`` side faces (face k between vertices k and k + 1,
    outward normal at angle ``pi/2 + 2 pi (k + 1/2) / n_sides``), then the base z = -t/2,
    then the base z = +t/2.
    """

    def __init__(self, diameter: float = 1.0, thickness: float = 0.5, n_sides: int = 290):
        if not (isinstance(n_sides, (int, np.integer)) and n_sides >= 3):
            raise ValueError(f"n_sides must be an integer >= 3, got {n_sides!r}")
        for name, value in (("diameter", diameter), ("thickness", thickness)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        self.diameter = float(diameter)
        self.thickness = float(thickness)
        self.n_sides = int(n_sides)
        radius = 0.5 * self.diameter
        phi = np.pi / 2 + 2 * np.pi * (np.arange(n_sides) + 0.5) / n_sides
        side_n = np.c_[np.cos(phi), np.sin(phi), np.zeros(n_sides)]
        side_c = np.full(n_sides, radius * np.cos(np.pi / n_sides))
        normals = np.r_[side_n, [[0, 0, -1.0], [0, 0, 1.0]]]
        offsets = np.r_[side_c, [0.5 * thickness, 0.5 * thickness]]
        super().__init__(normals, offsets)

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    def __repr__(self):
        return f"Prism(diameter={self.diameter}, thickness={self.thickness}, n_sides={self.n_sides})"
