"""Mass scaling (``Scene.mass_scaling``): the stiffest cells made heavier, for a longer step.

The explicit step is bounded by the fastest bond modes, and those sit on a few small cells
(docs/model.md section 6; the spread of the cells' own frequencies: benchmarks/RESULTS.md, "Mass
scaling"). Scaling up the mass and inertia of the cells whose own bond
frequency is highest, as Yade's density scaling does for quasi-static runs, lengthens the
step of the whole grain: with ``mass_scaling = s`` every cell whose frequency (``stability.
cell_frequencies``) exceeds ``c omega_max / s`` takes the factor ``(omega_cell / (c omega_max /
s))^2`` on its mass and inertia (its centroid, and so the bonds' and contacts' geometry, stay),
with ``c`` lowered until the scaled model's stability limit is at least ``s`` times the
faithful one (to the 1e-3 of the limit's estimate). The loading is quasi-static, so the inertia added to a few cells changes the
forces little where the grain is in equilibrium; during a crack's dynamic growth it does
change them. A deviation for speed, off by default (``s = 1``); how far the results move:
benchmarks/RESULTS.md, "Mass scaling".
"""

from __future__ import annotations

import numpy as np

from .stability import cell_frequencies, stability_limit

__all__ = ["scale_masses"]

# Rounds of lowering c: the first round meets the limit on most grains, and the limit falls
# monotonically with c, so more rounds than this mean a defect, not a hard grain.
_ROUNDS = 30
# The limit is met to the precision of its estimate (``stability._largest_eigenvalue``'s
# tolerance, 1e-4, with a margin), and each round lowers c by at least as much.
_MET = 1e-3


def with_masses(host, factor: np.ndarray):
    """``host`` with cell ``i``'s mass and inertia times ``factor[i]`` (``[n]``, >= 1)."""
    mass = host.mass * factor
    p, q = host.bond_cells[:, 0], host.bond_cells[:, 1]
    return host.replace(mass=mass, inertia=host.inertia * factor[:, None, None],
                        inv_inertia=host.inv_inertia / factor[:, None, None],
                        bond_mred=mass[p] * mass[q] / (mass[p] + mass[q]))


def scale_masses(host, params, scene, info: dict):
    """``(host, info)`` with the stiffest cells' masses scaled so that the stability limit is
    at least ``scene.mass_scaling`` times ``info``'s (``stability_limit`` of the faithful
    ``host``), to the estimate's precision (1e-3); ``info`` then holds the scaled model's limit
    and ``mass_scaling``: the cells scaled, the mass added (a fraction of the grain's) and the
    largest factor, beside ``dt_limit_unscaled``."""
    gain = float(scene.mass_scaling)
    terms = (params, scene.bond_tangential, scene.bond_forces == "energy", scene.bond_damping == "implicit")
    target = gain * info["dt_limit"]
    frequency = cell_frequencies(host, *terms[:3])
    level = 1.0
    for _ in range(_ROUNDS):
        factor = np.maximum(1.0, (frequency * gain / (level * info["omega_max"])) ** 2)
        scaled = with_masses(host, factor)
        limit = stability_limit(scaled, *terms)
        if limit["dt_limit"] >= target * (1.0 - _MET):
            break
        level *= limit["dt_limit"] / target * (1.0 - _MET)
    else:
        raise RuntimeError(f"mass scaling {gain:g} did not reach {target:.4g} (the stability limit "
                           f"{limit['dt_limit']:.4g} after {_ROUNDS} rounds)")
    summary = {"cells": int(np.sum(factor > 1.0)), "mass_added": float(np.sum((factor - 1.0) * host.mass) / np.sum(host.mass)),
               "largest_factor": float(factor.max())}
    return scaled, {**info, **limit, "dt_limit_unscaled": info["dt_limit"], "mass_scaling": summary}
