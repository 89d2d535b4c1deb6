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
from . import _vec as vec
from ._pytree import pytree_dataclass
from ._reduce import scatter_add

__all__ = ["Contacts", "contact_geometry"]


@pytree_dataclass
class Contacts:
    """The contact problem of one step, frozen at the configuration where it is posed, in
    Jacobian form: a point's relative velocity along its frame row m is
    ``e_m . (v_q - v_p) + g_q,m . w_q - g_p,m . w_p`` with ``g = arm x e_m``.

    Face points ``[b, k]``: ``face_frame [b, m, 3]`` (rows n (, t, s) of the bond frame),
    ``face_ang [b, k, 2, m, 3]`` (arm x e for p and q), ``face_gap``, ``face_rho``,
    ``face_mask``.
    Wall points ``[w]``: ``wall_frame [w, m, 3]``, ``wall_ang [w, m, 3]``, ``wall_gap``,
    ``wall_speed`` (of the wall along its normal), ``wall_rho``, ``wall_mask``.
    ``dashpots``: the implicit bond dashpots' rows of the same solve (``_dashpots``), or None.
    ``face_compliance [b, k]``: with compliant contacts (``Scene.contact_stiffness``), each
    face point's ``beta / (theta dt^2 K)``, K its stiffness (``_solver``); None for rigid ones.

    Impulses come as a tuple ``(face [b, k, m], wall [w, m])``, with ``bond [b, c]`` third
    when there are dashpot rows.

    ``rho`` is the Jacobi step over the point's effective inverse mass along n times its
    multiplicity (the points of its face, or of its cell on its wall): their rows of the
    Delassus operator are nearly parallel, so that an unscaled Jacobi step would overshoot
    by about that factor.
    """

    face_frame: jnp.ndarray
    face_ang: jnp.ndarray
    face_gap: jnp.ndarray
    face_rho: jnp.ndarray
    face_mask: jnp.ndarray
    wall_frame: jnp.ndarray
    wall_ang: jnp.ndarray
    wall_gap: jnp.ndarray
    wall_speed: jnp.ndarray
    wall_rho: jnp.ndarray
    wall_mask: jnp.ndarray
    dashpots: object = None
    face_compliance: object = None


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
    frame = bond_frame[:, :m_f]
    face_gap = vec.dot(sep, bond_frame[:, None, 0])
    ang = vec.cross(arm[:, :, :, None, :], frame[:, None, None, :, :])  # [b, k, 2, m, 3]
    inv_mass = 1.0 / model.mass
    inv_i = jnp.stack([inv_inertia[p], inv_inertia[q]], axis=1)[:, None]  # [b, 1, 2, 3, 3]
    ang_n = ang[:, :, :, 0]
    face_w = (inv_mass[p] + inv_mass[q])[:, None] + vec.sum_axis(vec.dot(ang_n, vec.matvec(inv_i, ang_n)), axis=2)

    c = model.wall_cell
    w_arm = model.wall_arm + rot.rotate_minus_identity(rotation[c], model.wall_arm)
    w_normal = model.wall_normal[model.wall_index]
    speed = params.velocity * model.wall_moving[model.wall_index]
    wall_gap = model.wall_gap0 + vec.dot(displacement[c] + w_arm - model.wall_arm, w_normal) - speed * time
    wall_frame = jnp.concatenate([w_normal[:, None], model.wall_tangents[model.wall_index]], axis=1)[:, :m_w]
    wall_ang = vec.cross(w_arm[:, None, :], wall_frame)
    wall_w = inv_mass[c] + vec.dot(wall_ang[:, 0], vec.matvec(inv_inertia[c], wall_ang[:, 0]))
    points = vec.sum_axis(model.face_mask.astype(face_w.dtype), axis=1)[:, None]
    face_d = face_w * points
    compliance = None
    if scene.contact_stiffness is not None:
        k_face = scene.contact_stiffness * params.k_n * model.bond_area / model.bond_length
        beta = scene.contact_correction if scene.contact_law == "gap" else 1.0
        compliance = jnp.broadcast_to(beta * points / (scene.theta * model.dt**2 * k_face[:, None]),
                                      face_gap.shape)
        face_d = face_d + compliance
    return Contacts(
        face_compliance=compliance,
        face_frame=frame,
        face_ang=ang,
        face_gap=face_gap,
        face_rho=model.jacobi_step / face_d,
        face_mask=model.face_mask,
        wall_frame=wall_frame,
        wall_ang=wall_ang,
        wall_gap=wall_gap,
        wall_speed=speed,
        wall_rho=model.jacobi_step / (wall_w * model.wall_multiplicity),
        wall_mask=model.wall_mask,
    )


def impulses_to_cells(model, contacts: Contacts, impulses):
    """Net ``[n, 6]`` (impulse, angular impulse) on the cells, in one scatter.

    Face and bond impulses act on q (minus on p); wall impulses on the cell.
    """
    n = model.mass.shape[0]
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    pf = impulses[0] * contacts.face_mask[..., None]
    lin = vec.combine(vec.sum_axis(pf, axis=1), contacts.face_frame)  # [b, 3]
    ang = vec.sum_axis(vec.combine(pf[:, :, None, :], contacts.face_ang), axis=1)  # [b, 2, 3]
    if contacts.dashpots is not None:
        rows = contacts.dashpots
        pb = impulses[2] * rows.mask[:, None]
        lin = lin + vec.combine(pb, rows.frame)
        ang = ang + vec.combine(pb[:, None, :], rows.ang)
    pw = impulses[1] * contacts.wall_mask[:, None]
    w_lin = vec.combine(pw, contacts.wall_frame)
    w_ang = vec.combine(pw, contacts.wall_ang)
    values = jnp.concatenate([
        jnp.concatenate([lin, ang[:, 1]], axis=1),
        -jnp.concatenate([lin, ang[:, 0]], axis=1),
        jnp.concatenate([w_lin, w_ang], axis=1),
    ])
    index = jnp.concatenate([q, p, model.wall_cell])
    return scatter_add(values, index, n)


def relative_velocities(model, contacts: Contacts, velocity6):
    """Relative velocities in the rows' frames, from ``velocity6 [n, 6]`` (v, w): a tuple like
    the impulses, ``([b, k, m]`` (q minus p), ``[w, m]`` (cell minus wall) ``(, [b, c]))``."""
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    vp, vq = velocity6[p], velocity6[q]
    dv = (vq[:, :3] - vp[:, :3])[:, None, :]
    lin = vec.dot(contacts.face_frame, dv)  # [b, m]
    ang = (vec.dot(contacts.face_ang[:, :, 1], vq[:, None, None, 3:])
           - vec.dot(contacts.face_ang[:, :, 0], vp[:, None, None, 3:]))  # [b, k, m]
    u_face = lin[:, None, :] + ang
    vc = velocity6[model.wall_cell]
    u_wall = vec.dot(contacts.wall_frame, vc[:, None, :3]) + vec.dot(contacts.wall_ang, vc[:, None, 3:])
    u_wall = u_wall.at[:, 0].add(-contacts.wall_speed)
    if contacts.dashpots is None:
        return u_face, u_wall
    rows = contacts.dashpots
    u_bond = (vec.dot(rows.frame, dv) + vec.dot(rows.ang[:, 1], vq[:, None, 3:])
              - vec.dot(rows.ang[:, 0], vp[:, None, 3:]))
    return u_face, u_wall, u_bond
