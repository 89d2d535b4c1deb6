"""Reproducible random seed points in a domain (uniform, optionally with a hard core)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .domain import Polytope

__all__ = ["random_seeds"]

# Random sequential addition of hard spheres jams near this packing fraction in 3D.
_RSA_JAMMING = 0.38
# Candidates tried per requested seed before giving up.
_ATTEMPTS_PER_SEED = 200


def random_seeds(domain: Polytope, n_cells: int, seed: int = 0, min_distance: float | None = None) -> np.ndarray:
    """``[n_cells, 3]`` points uniform in ``domain``, reproducible from ``seed``.

    With ``min_distance`` the points are placed by random sequential addition: candidates
    closer than ``min_distance`` to an accepted point are rejected (a hard core that avoids
    sliver cells). The result depends only on ``(domain, n_cells, seed, min_distance)``.

    Raises:
        ValueError: ``n_cells < 2``, a ``seed`` that is not an integer >= 0 (None too: every
            grain is reproducible), a negative or non-finite ``min_distance``, or one too
            large to place ``n_cells`` points (checked against the jamming density first,
            then after a bounded number of candidates).
    """
    if not isinstance(domain, Polytope):
        raise ValueError(f"domain must be a Polytope (Prism, Box, ...), got {type(domain).__name__}")
    if not (isinstance(n_cells, (int, np.integer)) and n_cells >= 2):
        raise ValueError(f"n_cells must be an integer >= 2, got {n_cells!r}")
    n_cells = int(n_cells)
    if isinstance(seed, bool) or not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"seed must be an integer >= 0 (the grain is reproducible from it), got {seed!r}")
    rng = np.random.default_rng(seed)
    if min_distance is None or min_distance == 0:
        return _uniform(domain, n_cells, rng)
    if not (np.isfinite(min_distance) and min_distance > 0):
        raise ValueError(f"min_distance must be a finite number >= 0, got {min_distance!r}")
    limit = _jamming_distance(domain, n_cells)
    if min_distance > limit:
        raise ValueError(
            f"min_distance={min_distance:g} is too large to place n_cells={n_cells} seeds in a "
            f"domain of volume {domain.volume:.6g}: random sequential addition jams near packing "
            f"fraction {_RSA_JAMMING}, so min_distance must be <= {limit:.6g}"
        )
    return _hard_core(domain, n_cells, rng, float(min_distance))


def _jamming_distance(domain: Polytope, n: int) -> float:
    """The hard-core distance at which ``n`` spheres centred in the domain would reach the
    jamming fraction of the domain grown by their radius (which the spheres near the walls
    partly fill)."""
    d = (_RSA_JAMMING * 6 * domain.volume / (np.pi * n)) ** (1 / 3)
    for _ in range(6):
        grown = Polytope(domain.normals, domain.offsets + 0.5 * d).volume
        d = (_RSA_JAMMING * 6 * grown / (np.pi * n)) ** (1 / 3)
    return d


def _uniform(domain: Polytope, n: int, rng: np.random.Generator) -> np.ndarray:
    lo, hi = domain.bounds
    fraction = domain.volume / np.prod(hi - lo)
    out = np.empty((0, 3))
    while len(out) < n:
        batch = int(1.2 * (n - len(out)) / fraction) + 16
        cand = rng.uniform(lo, hi, size=(batch, 3))
        out = np.concatenate([out, cand[domain.contains(cand)]])
    return out[:n]


def _hard_core(domain: Polytope, n: int, rng: np.random.Generator, dmin: float) -> np.ndarray:
    accepted = np.empty((0, 3))
    tried = 0
    budget = _ATTEMPTS_PER_SEED * n
    while len(accepted) < n and tried < budget:
        cand = _uniform(domain, min(max(n - len(accepted), 64), budget - tried), rng)
        tried += len(cand)
        if len(accepted):
            dist, _ = cKDTree(accepted).query(cand, distance_upper_bound=dmin)
            cand = cand[~np.isfinite(dist)]
        # Resolve conflicts inside the batch in draw order, as sequential addition would.
        pairs = cKDTree(cand).query_pairs(dmin, output_type="ndarray")
        keep = np.ones(len(cand), bool)
        if len(pairs):
            pairs = np.sort(pairs, axis=1)
            pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
            for i, j in pairs:
                if keep[i]:
                    keep[j] = False
        accepted = np.concatenate([accepted, cand[keep]])
    if len(accepted) < n:
        raise ValueError(
            f"min_distance={dmin:g} is too large: placed only {len(accepted)} of n_cells={n} seeds "
            f"after {tried} candidates; use a smaller min_distance or fewer cells"
        )
    return accepted[:n]
