"""Fragments: connected components of the cell graph over the intact bonds, and the grain's parts:
fragments with pieces joined only by a thin ligament of intact bonds counted apart (host,
numpy/scipy)."""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .tessellation import Tessellation

__all__ = ["Fragments", "fragments", "LIGAMENT", "MAIN", "parts"]


LIGAMENT = 0.1  # the largest intact area joining two parts, as a fraction of the section d x h
MAIN = 0.1  # a main part (or fragment) holds more than this fraction of the mass


@dataclasses.dataclass(frozen=True)
class Fragments:
    """Connected components of the cell graph over the intact bonds.

    Attributes:
        label: ``[n_cells]`` fragment of each cell, numbered by decreasing mass.
        mass: ``[n_fragments]`` mass fractions (unit density / total volume), decreasing.
    """

    label: np.ndarray
    mass: np.ndarray

    def main(self, threshold: float = MAIN) -> int:
        """How many fragments exceed ``threshold`` of the mass."""
        return int(np.sum(self.mass > threshold))


def fragments(tess: Tessellation, intact: np.ndarray) -> Fragments:
    """The fragments of ``tess`` when only the bonds with ``intact [n_bonds]`` hold."""
    intact = np.asarray(intact, bool)
    if intact.shape != (tess.n_faces,):
        raise ValueError(f"intact must have shape [{tess.n_faces}] (one per bond), got {intact.shape}")
    p, q = tess.face_cells[intact].T
    graph = coo_matrix((np.ones(len(p)), (p, q)), shape=(tess.n_cells,) * 2)
    _, label = connected_components(graph, directed=False)
    mass = np.bincount(label, weights=tess.volume) / tess.volume.sum()
    order = np.argsort(-mass, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return Fragments(label=rank[label], mass=mass[order])


_DENSE = 400  # parts of at most this many cells are bisected with a dense eigensolver


def _section(tess: Tessellation) -> float:
    """The diametral section d x h of a prism (of another domain: its volume^(2/3))."""
    dom = tess.domain
    if hasattr(dom, "diameter") and hasattr(dom, "thickness"):
        return float(dom.diameter * dom.thickness)
    return float(tess.volume.sum() ** (2 / 3))


def _bisect(cells, p, q, w, volume, least):
    """The cheapest cut of the connected cells ``cells`` (the intact bonds ``p, q`` among them,
    areas ``w``) into two sides each above ``least`` volume: spectral bisection (the second
    generalised eigenvector of the area-weighted graph Laplacian against the cell volumes,
    whose level sets follow the narrowest necks) with a sweep over its order. Returns
    ``(area, side mask over cells)`` or ``(inf, None)`` where no such cut exists."""
    n = len(cells)
    local = np.full(volume.shape[0], -1)
    local[cells] = np.arange(n)
    i, j = local[p], local[q]
    lap = sp.coo_matrix((np.concatenate([-w, -w]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))
    lap = (lap + sp.diags(np.asarray(-lap.sum(axis=1)).ravel())).tocsc()
    vol = volume[cells]
    if n <= _DENSE:
        _, vec = scipy.linalg.eigh(lap.toarray(), np.diag(vol), subset_by_index=[1, 1])
    else:
        # Shift-invert just below 0: (L + s M) is positive definite, the two smallest modes are found.
        shift = -1e-6 * lap.diagonal().mean() / vol.mean()
        val, vec = scipy.sparse.linalg.eigsh(lap, k=2, M=sp.diags(vol).tocsc(), sigma=shift, which="LM")
        vec = vec[:, [int(np.argmax(val))]]
    order = np.argsort(vec[:, 0], kind="stable")
    pos = np.empty(n, int)
    pos[order] = np.arange(n)
    # cut[k]: the area of the bonds with one cell among the first k of the order.
    lo, hi = np.minimum(pos[i], pos[j]), np.maximum(pos[i], pos[j])
    cut = np.cumsum(np.bincount(lo + 1, w, n + 1) - np.bincount(hi + 1, w, n + 1))
    before = np.concatenate([[0.0], np.cumsum(vol[order])])
    ok = (before > least) & (before[-1] - before > least)
    if not ok.any():
        return np.inf, None
    k = int(np.flatnonzero(ok)[np.argmin(cut[ok])])
    side = np.zeros(n, bool)
    side[order[:k]] = True
    return float(cut[k]), side


def parts(tess: Tessellation, intact: np.ndarray, ligament: float = LIGAMENT, threshold: float = MAIN) -> Fragments:
    """The grain's parts under the bonds ``intact [n_bonds]``: its fragments, each fragment
    above ``threshold`` of the mass split further, recursively, wherever intact faces of total
    area at most ``ligament`` x the section d x h join two pieces each above ``threshold`` of
    the mass (found by spectral bisection, ``_bisect``). ``ligament = 0`` gives the fragments.
    Labels and masses as ``fragments``'s (by decreasing mass)."""
    if not (0 <= ligament < 1):
        raise ValueError(f"ligament must lie in [0, 1) (a fraction of the section d x h), got {ligament!r}")
    if not (0 < threshold < 0.5):
        raise ValueError(f"threshold must lie in (0, 0.5) (a fraction of the mass), got {threshold!r}")
    intact = np.asarray(intact, bool)
    frags = fragments(tess, intact)
    if ligament == 0:
        return frags
    p, q = tess.face_cells[intact].T
    w = tess.face_area[intact]
    least, limit = threshold * tess.volume.sum(), ligament * _section(tess)
    label = frags.label.copy()
    todo = list(range(frags.main(threshold)))
    while todo:
        old = todo.pop()
        cells = np.flatnonzero(label == old)
        if tess.volume[cells].sum() <= 2 * least:
            continue
        inside = (label[p] == old) & (label[q] == old)
        area, side = _bisect(cells, p[inside], q[inside], w[inside], tess.volume, least)
        if area <= limit:
            new = label.max() + 1
            label[cells[side]] = new
            todo += [old, new]
    mass = np.bincount(label, weights=tess.volume) / tess.volume.sum()
    order = np.argsort(-mass, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return Fragments(label=rank[label], mass=mass[order])
