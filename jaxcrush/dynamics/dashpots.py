"""Implicit bond dashpots (``Scene.bond_damping = "implicit"``): rows of the contact solve.

The paper's dashpots are explicit: the force ``-eta U`` uses the start-of-step velocities,
and with per-bond critical damping the stable step is then several times below the undamped
limit (docs/model.md section 6). Implicit, the dashpot impulse of a step uses the end-of-step
relative velocity of the cohesion points, ``Q = -a U+`` with ``a = dt eta`` per component
(n, t, s); with ``U+ = U_free + W Q + (contact coupling)`` that is the minimiser of
``0.5 Q.(W + 1/a) Q + Q.U_free``: unconstrained (never projected) rows of the same Jacobi /
APGD iteration as the contacts. A row's update is ``Q <- Q - rho (U + Q / a)``, stored as
``Q <- Q - rho U - decay Q`` so that ``a = 0`` (no damping) is a row that stays at zero.

With implicit springs (``Scene.bond_springs``) the same rows carry the springs' end-of-step
correction too: ``a = dt (eta + theta dt k)`` (``bonds.bond_row_eta``), the impulse
``-k theta dt^2 U+`` that takes the spring force from the posed configuration to the end of the
step, to first order.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import vec
from .pytree import pytree_dataclass

__all__ = ["DashpotRows", "dashpot_rows"]


@pytree_dataclass
class DashpotRows:
    """Component tuples like ``Contacts``: ``frame`` (c bond frame rows, c = 3 in case A, 1 in
    case B, components ``[b]``), ``ang`` (a pair, p then q, of c rows arm x e, the arms from
    the centroids to the seeds), ``rho`` and ``decay [c, b]`` (the row's update
    coefficients), ``mask [b]`` (intact bonds)."""

    frame: tuple
    ang: tuple
    rho: jnp.ndarray
    decay: jnp.ndarray
    mask: jnp.ndarray


def dashpot_rows(model, scene, frame, arm, eta, intact, inv_inertia, seed_vector=None) -> DashpotRows:
    """The dashpot rows in the configuration where the step's problem is posed.

    Args:
        frame: the bond frames (rows, components ``[b]``); arm: the centroid-to-seed arms of
            p and q (a pair of vectors).
        eta: ``[b, c]`` dashpot coefficients; intact: ``[b]``.
        inv_inertia: world-frame inverse inertia (rows, components ``[n]``).
        seed_vector: with ``bond_forces="energy"``, the seed-seed vectors d (a vector of
            ``[b]``): the rows are then the stretch rates dDelta_i/dt, which add the turn of
            the frame with the pair's mean rotation, ``d . (omega_mid x e_i)`` with
            ``omega_mid = (omega_p + omega_q) / 2`` (the mean rotation's rate to first order in
            the pair's relative rotation), to the relative velocity of the seeds.

    The Jacobi step of a row is ``omega / (W_rr m + 1 / a)`` with ``W_rr`` the row's effective
    inverse mass and ``m`` its multiplicity: the bond's normal row (and, with cell friction,
    its tangential rows) is nearly parallel to the face's contact points.
    """
    n_comp = eta.shape[1]
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    e = tuple(frame[:n_comp])
    ang = tuple(tuple(vec.cross(arm[s], row) for row in e) for s in (0, 1))
    if seed_vector is not None:
        # The rows enter as ang_q . w_q - ang_p . w_p: the frame's half on each cell.
        spin = tuple(vec.scale(0.5, vec.cross(row, seed_vector)) for row in e)
        ang = (tuple(vec.sub(a, b) for a, b in zip(ang[0], spin)), tuple(vec.add(a, b) for a, b in zip(ang[1], spin)))
    inv_mass = 1.0 / model.mass
    inv_i = tuple(tuple(vec.at(row, cells) for row in vec.rows(inv_inertia)) for cells in (p, q))
    w_rr = (inv_mass[p] + inv_mass[q])[:, None] + jnp.stack([
        sum(vec.dot(ang[s][c], vec.matvec(inv_i[s], ang[s][c])) for s in (0, 1)) for c in range(n_comp)], axis=1)
    points = vec.sum_axis(model.face_mask.astype(w_rr.dtype), axis=1)
    shared = jnp.ones((n_comp,), w_rr.dtype)
    if not scene.cell_friction:
        shared = shared.at[1:].set(0.0)
    mult = 1.0 + points[:, None] * shared
    a = model.dt * eta
    denominator = a * w_rr * mult + 1.0
    return DashpotRows(
        frame=e,
        ang=ang,
        rho=(model.jacobi_step * a / denominator).T,
        decay=(model.jacobi_step / denominator).T,
        mask=intact,
    )
