"""Post-processing of a run (host side, numpy/scipy): fragments, the grain's parts,
percolation, the crack surface, the damage zone and the crack pattern.

Everything works from the tessellation and the per-bond break steps (``Result.
bond_break_step [n_bonds]``, -1 while intact), so it applies to any record of a run.

The crack rules (percolation, the pattern, the damage zone's main crack) read the grain's
*parts* (``parts``): its fragments, with two pieces that hang together only by a ligament of
intact bonds (at most ``LIGAMENT`` of the diametral section d x h) counted apart. A run whose
crack has crossed the grain but for such a ligament carries next to nothing (at the 5 % force
drop of the study's runs the ligaments measured 3-11 % of the section, ``benchmarks/
ligaments.py``); the strict fragments would call it intact.
"""

from __future__ import annotations

import math

import meshio
import numpy as np

from ..grain.fragments import LIGAMENT, MAIN, Fragments, fragments, parts
from ..grain.tessellation import Tessellation
from ..io.export import faces_mesh

__all__ = [
    "Fragments", "fragments", "LIGAMENT", "parts", "broken_before", "percolation", "crack_surface",
    "damage_zone_width", "classify_pattern",
]

def broken_before(break_step: np.ndarray, step: int) -> np.ndarray:
    """``[n_bonds]`` bonds broken in the first ``step`` steps."""
    return (break_step >= 0) & (break_step < step)


def percolation(tess: Tessellation, break_step: np.ndarray, record_every: int, top_displacement: np.ndarray,
                threshold: float = MAIN, ligament: float = LIGAMENT) -> tuple[int | None, float]:
    """The first record at which the crack percolates: two or more parts (``parts``) each above
    ``threshold`` of the mass. Returns ``(record index, top displacement)`` or ``(None, nan)``.

    Args:
        break_step: ``[n_bonds]``; record_every: steps per record; top_displacement: ``[T]``.
    """
    if not (0 < threshold < 0.5):
        raise ValueError(f"threshold must lie in (0, 0.5), got {threshold!r}")
    top_displacement = np.asarray(top_displacement)
    ends = (np.arange(len(top_displacement)) + 1) * record_every
    # Parts change only where bonds break: bisect over the records (percolation is monotone,
    # a broken bond never heals).
    def split(r):
        return parts(tess, ~broken_before(break_step, ends[r]), ligament, threshold).main(threshold) >= 2

    if len(ends) == 0 or not split(len(ends) - 1):
        return None, float("nan")
    lo, hi = 0, len(ends) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if split(mid):
            hi = mid
        else:
            lo = mid + 1
    return lo, float(top_displacement[lo])


def crack_surface(tess: Tessellation, break_step: np.ndarray, break_mode: np.ndarray, dt: float) -> meshio.Mesh:
    """The faces of the broken bonds (exact polygons, in the reference configuration) as a
    meshio mesh with cell data ``face_id``, ``area``, ``break_time`` (the end of the step in
    which the bond broke: step k ends at (k + 1) dt, the records' convention) and
    ``break_mode`` (0 tension, 1 shear t, 2 shear s)."""
    broken = np.flatnonzero(np.asarray(break_step) >= 0)
    return faces_mesh(tess, broken, cell_data={
        "break_time": (np.asarray(break_step)[broken] + 1) * float(dt),
        "break_mode": np.asarray(break_mode)[broken],
    })


def _main_crack(tess, frags: Fragments, broken: np.ndarray) -> np.ndarray:
    """The broken faces that bound a main part (above 10 % of the mass): their two cells lie in
    different parts, at least one of them main. A broken bond inside a part (a micro-crack
    that separates nothing) is not part of it."""
    a, b = frags.label[tess.face_cells[:, 0]], frags.label[tess.face_cells[:, 1]]
    main = frags.main()
    return broken & (a != b) & ((a < main) | (b < main))


def damage_zone_width(tess: Tessellation, broken: np.ndarray, quantile: float = 0.9) -> float:
    """Width of the band along the main crack that holds ``quantile`` of the broken faces (by
    area): twice that quantile of each broken face's in-section distance from the main crack's
    mean line (the area-weighted least-squares line, seen along the axis, through the
    centroids of the faces of ``_main_crack``). Meant for one straight crack (the diametral
    one, claim 10); the crack's own roughness counts as damage, as it does on a picture of the
    broken faces seen along the axis. NaN while the grain is one part."""
    broken = np.asarray(broken, bool)
    frags = parts(tess, ~broken)
    if frags.main() < 2:
        return float("nan")
    crack = _main_crack(tess, frags, broken)
    c, wc = tess.face_centroid[crack][:, :2], tess.face_area[crack]
    centre = (wc[:, None] * c).sum(axis=0) / wc.sum()
    spread = ((c - centre) * wc[:, None]).T @ (c - centre)
    normal = np.linalg.eigh(spread)[1][:, 0]  # across the line: the direction of least spread
    d = np.abs((tess.face_centroid[broken][:, :2] - centre) @ normal)
    w = tess.face_area[broken]
    order = np.argsort(d)
    cum = np.cumsum(w[order]) / w.sum()
    return float(2 * d[order][np.searchsorted(cum, quantile)])


def _segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((x - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(x - (a + t[:, None] * ab), axis=1)


def classify_pattern(tess: Tessellation, broken: np.ndarray, alpha: float | None, band: float = 0.1,
                     share: float = 0.6) -> str:
    """The crack pattern of the broken bonds ``[n_bonds]`` (a mask), by a geometric rule.

    In the cross-section (x, y), with R = d / 2, the top contact T = (0, R) and, for
    ``alpha`` (the lateral contacts' half angle; None for the diametral scene), the lateral
    contacts L = (+-R sin alpha, -R cos alpha):

    * "intact": fewer than two parts (``parts``) above 10 % of the mass;
    * "diametral": at least ``share`` of the broken area within ``band`` (units of d) of the
      plane x = 0, spanning at least 0.6 d in y (the crack runs between the top and bottom
      contacts);
    * "inverted Y": (alpha given and R sin alpha >= 1.5 band) at least ``share`` of the broken
      area within ``band`` of the two segments T-L, each segment holding at least 20 % of it;
    * "other": anything else.
    """
    broken = np.asarray(broken, bool)
    if parts(tess, ~broken).main() < 2:
        return "intact"
    x = tess.face_centroid[broken][:, :2]
    w = tess.face_area[broken] / tess.face_area[broken].sum()
    d = getattr(tess.domain, "diameter", 1.0)
    r, band = 0.5 * d, band * d
    near = np.abs(x[:, 0]) < band
    if w[near].sum() >= share and np.ptp(x[near, 1]) >= 0.6 * d:
        return "diametral"
    if alpha is not None and r * math.sin(alpha) >= 1.5 * band:
        top = np.array([0.0, r])
        dist = [_segment_distance(x, top, np.array([s * r * math.sin(alpha), -r * math.cos(alpha)]))
                for s in (1.0, -1.0)]
        on = [d < band for d in dist]
        if w[on[0] | on[1]].sum() >= share and min(w[on[0]].sum(), w[on[1]].sum()) >= 0.2:
            return "inverted Y"
    return "other"
