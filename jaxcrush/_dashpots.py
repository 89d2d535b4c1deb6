"""Implicit bond dashpots (``Scene.bond_damping = "implicit"``): rows of the contact solve.

The paper's dashpots are explicit: the force ``-eta U`` uses the start-of-step velocities,
and with per-bond critical damping the stable step is then about 7x below the undamped
limit (DESIGN.md section 3). Implicit, the dashpot impulse of a step uses the end-of-step
relative velocity of the cohesion points, ``Q = -a U+`` with ``a = dt eta`` per component
(n, t, s); with ``U+ = U_free + W Q + (contact coupling)`` that is the minimiser of
``0.5 Q.(W + 1/a) Q + Q.U_free``: unconstrained (never projected) rows of the same Jacobi /
APGD iteration as the contacts. A row's update is ``Q <- Q - rho (U + Q / a)``, stored as
``Q <- Q - rho U - decay Q`` so that ``a = 0`` (no damping) is a row that stays at zero.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import _vec as vec
from ._pytree import pytree_dataclass

__all__ = ["DashpotRows", "dashpot_rows"]


@pytree_dataclass
class DashpotRows:
    """Component-major like ``Contacts``: ``frame [c, 3, b]`` (bond frame rows, c = 3 in case
    A, 1 in case B), ``ang [2, c, 3, b]`` (arm x e for p and q, the arms from the centroids to
    the seeds), ``rho`` and ``decay [c, b]`` (the row's update coefficients), ``mask [b]``
    (intact bonds)."""

    frame: jnp.ndarray
    ang: jnp.ndarray
    rho: jnp.ndarray
    decay: jnp.ndarray
    mask: jnp.ndarray


def dashpot_rows(model, scene, frame, arm, eta, intact, inv_inertia) -> DashpotRows:
    """The dashpot rows in the configuration where the step's problem is posed.

    Args:
        frame: ``[b, 3, 3]`` bond frames; arm: ``[b, 2, 3]`` centroid-to-seed arms of p and q.
        eta: ``[b, c]`` dashpot coefficients; intact: ``[b]``.
        inv_inertia: ``[n, 3, 3]`` world-frame inverse inertia.

    The Jacobi step of a row is ``omega / (W_rr m + 1 / a)`` with ``W_rr`` the row's effective
    inverse mass and ``m`` its multiplicity: the bond's normal row (and, with cell friction,
    its tangential rows) is nearly parallel to the face's contact points.
    """
    n_comp = eta.shape[1]
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    e = frame[:, :n_comp]
    ang = vec.cross(arm[:, :, None, :], e[:, None, :, :])  # [b, 2, c, 3]
    inv_mass = 1.0 / model.mass
    inv_i = jnp.stack([inv_inertia[p], inv_inertia[q]], axis=1)[:, :, None]  # [b, 2, 1, 3, 3]
    w_rr = (inv_mass[p] + inv_mass[q])[:, None] + vec.sum_axis(vec.dot(ang, vec.matvec(inv_i, ang)), axis=1)
    points = vec.sum_axis(model.face_mask.astype(w_rr.dtype), axis=1)
    shared = jnp.ones((n_comp,), w_rr.dtype)
    if not scene.cell_friction:
        shared = shared.at[1:].set(0.0)
    mult = 1.0 + points[:, None] * shared
    a = model.dt * eta
    denominator = a * w_rr * mult + 1.0
    return DashpotRows(
        frame=jnp.transpose(e, (1, 2, 0)),
        ang=jnp.transpose(ang, (1, 2, 3, 0)),
        rho=(model.jacobi_step * a / denominator).T,
        decay=(model.jacobi_step / denominator).T,
        mask=intact,
    )
