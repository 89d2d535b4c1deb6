"""Fragments: connected components of the cell graph over the intact bonds (host, numpy/scipy)."""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .tessellation import Tessellation

__all__ = ["Fragments", "fragments"]


@dataclasses.dataclass(frozen=True)
class Fragments:
    """Connected components of the cell graph over the intact bonds.

    Attributes:
        label: ``[n_cells]`` fragment of each cell, numbered by decreasing mass.
        mass: ``[n_fragments]`` mass fractions (unit density / total volume), decreasing.
    """

    label: np.ndarray
    mass: np.ndarray

    def main(self, threshold: float = 0.1) -> int:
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
