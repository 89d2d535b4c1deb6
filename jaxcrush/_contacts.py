"""Unilateral contacts: cell-cell face points and cell-wall points (device side).

Every interior face carries contact points from the start, bonded or not (cohesion at the
seeds leaves each cell free to spin about its seed; only the face contacts stop it). A face
point is a material point of both cells, coincident in the reference configuration; its
gap is the normal separation of the two copies, ``g = n . (x_q(V) - x_p(V))``, along the
bond frame's normal. A wall point is a vertex of the grain's surface; its gap is its
distance to the wall plane. Impulses are expressed in the point's frame (n, t, s) and act
on q (and, opposite, on p) or on the cell touching the wall.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import _rotation as rot
from ._pytree import pytree_dataclass
from ._reduce import scatter_add

__all__ = ["Contacts", "contact_geometry"]


@pytree_dataclass
class Contacts:
    """The contact problem of one step, frozen at the configuration where it is posed.

    Face points ``[b, k]``: ``face_frame [b, m, 3]`` (rows n (, t, s)), ``face_arm
    [b, k, 2, 3]`` (point minus centroid of p and q, current), ``face_gap``, ``face_rho``
    (Jacobi step over the point's effective inverse mass), ``face_mask``.
    Wall points ``[w]``: ``wall_frame [w, m, 3]``, ``wall_arm [w, 3]``, ``wall_gap``,
    ``wall_speed`` (of the wall along its normal), ``wall_rho``, ``wall_mask``.
    """

    face_frame: jnp.ndarray
    face_arm: jnp.ndarray
    face_gap: jnp.ndarray
    face_rho: jnp.ndarray
    face_mask: jnp.ndarray
    wall_frame: jnp.ndarray
    wall_arm: jnp.ndarray
    wall_gap: jnp.ndarray
    wall_speed: jnp.ndarray
    wall_rho: jnp.ndarray
    wall_mask: jnp.ndarray


def contact_geometry(model, params, scene, displacement, rotation, bond_frame, time, inv_inertia):
    """Gaps, frames, arms and Jacobi steps of every contact point in a configuration.

    Args:
        displacement ``[n, 3]``, rotation ``[n, 4]``: the configuration.
        bond_frame: ``[b, 3, 3]`` the bond frames there (shared by the face points).
        time: the time of the configuration (positions the moving walls).
        inv_inertia: ``[n, 3, 3]`` world-frame inverse inertia there.
    """
    m_f = 3 if scene.cell_friction else 1
    m_w = 3 if scene.wall_friction else 1
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    arm0 = model.face_arm
    change = jnp.stack([rot.rotate_minus_identity(rotation[p][:, None, :], arm0[:, :, 0]),
                        rot.rotate_minus_identity(rotation[q][:, None, :], arm0[:, :, 1])], axis=2)
    arm = arm0 + change
    sep = (displacement[q] - displacement[p])[:, None, :] + change[:, :, 1] - change[:, :, 0]
    normal = bond_frame[:, 0]
    face_gap = jnp.einsum("bkd,bd->bk", sep, normal)
    inv_mass = 1.0 / model.mass
    face_w = (inv_mass[p] + inv_mass[q])[:, None] + _angular_term(arm[:, :, 0], normal[:, None], inv_inertia[p][:, None]) \
        + _angular_term(arm[:, :, 1], normal[:, None], inv_inertia[q][:, None])

    c = model.wall_cell
    w_arm = model.wall_arm + rot.rotate_minus_identity(rotation[c], model.wall_arm)
    w_normal = model.wall_normal[model.wall_index]
    speed = params.velocity * model.wall_moving[model.wall_index]
    travel = speed * time
    wall_gap = model.wall_gap0 + jnp.einsum("wd,wd->w", displacement[c] + w_arm - model.wall_arm, w_normal) - travel
    wall_frame = jnp.concatenate([w_normal[:, None], model.wall_tangents[model.wall_index]], axis=1)[:, :m_w]
    wall_w = inv_mass[c] + _angular_term(w_arm, w_normal, inv_inertia[c])
    return Contacts(
        face_frame=bond_frame[:, :m_f],
        face_arm=arm,
        face_gap=face_gap,
        face_rho=model.jacobi_step / face_w,
        face_mask=model.face_mask,
        wall_frame=wall_frame,
        wall_arm=w_arm,
        wall_gap=wall_gap,
        wall_speed=speed,
        wall_rho=model.jacobi_step / wall_w,
        wall_mask=model.wall_mask,
    )


def _angular_term(arm, direction, inv_inertia):
    """``(a x d) . I^-1 (a x d)`` broadcast over leading axes."""
    ad = jnp.cross(arm, jnp.broadcast_to(direction, arm.shape))
    return jnp.einsum("...i,...ij,...j->...", ad, inv_inertia, ad)


def impulses_to_cells(model, contacts: Contacts, face_impulse, wall_impulse):
    """Net impulse ``[n, 3]`` and angular impulse ``[n, 3]`` on the cells.

    ``face_impulse [b, k, m]`` acts on q (minus on p); ``wall_impulse [w, m]`` on the cell.
    """
    n = model.mass.shape[0]
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    j = jnp.einsum("bkm,bmd->bkd", face_impulse * contacts.face_mask[..., None], contacts.face_frame)
    f = j.sum(axis=1)
    tq = jnp.cross(contacts.face_arm[:, :, 1], j).sum(axis=1)
    tp = jnp.cross(contacts.face_arm[:, :, 0], j).sum(axis=1)
    jw = jnp.einsum("wm,wmd->wd", wall_impulse * contacts.wall_mask[:, None], contacts.wall_frame)
    tw = jnp.cross(contacts.wall_arm, jw)
    c = model.wall_cell
    lin = scatter_add(f, q, n) - scatter_add(f, p, n) + scatter_add(jw, c, n)
    ang = scatter_add(tq, q, n) - scatter_add(tp, p, n) + scatter_add(tw, c, n)
    return lin, ang


def relative_velocities(model, contacts: Contacts, velocity, angular_velocity):
    """Relative velocities at the points in their frames: ``[b, k, m]`` (q minus p) and
    ``[w, m]`` (cell minus wall)."""
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    arm = contacts.face_arm
    vq = velocity[q][:, None] + jnp.cross(angular_velocity[q][:, None], arm[:, :, 1])
    vp = velocity[p][:, None] + jnp.cross(angular_velocity[p][:, None], arm[:, :, 0])
    u_face = jnp.einsum("bkd,bmd->bkm", vq - vp, contacts.face_frame)
    c = model.wall_cell
    vc = velocity[c] + jnp.cross(angular_velocity[c], contacts.wall_arm)
    u_wall = jnp.einsum("wd,wmd->wm", vc, contacts.wall_frame)
    u_wall = u_wall.at[:, 0].add(-contacts.wall_speed)
    return u_face, u_wall
