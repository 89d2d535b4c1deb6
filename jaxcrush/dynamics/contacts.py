"""Unilateral contacts: cell-cell face points and cell-wall points (device side).

Every interior face carries contact points from the start, bonded or not (cohesion at the
seeds leaves each cell free to spin about its seed; only the face contacts stop it). A face
point is a material point of both cells, coincident in the reference configuration; its
gap is the normal separation of the two copies, ``g = n . (x_q(V) - x_p(V))``, along the
bond frame's normal, and its impulse acts at the midpoint of the two copies (where the
relative velocity is the gap's rate, the frame's turn included). A wall point is a vertex
of the grain's surface; its gap is its distance to the wall plane. Impulses are expressed in
the point's frame (n, t, s) and act on q (and, opposite, on p) or on the cell touching the
wall.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import rotation as rot
from . import vec
from .pytree import pytree_dataclass

__all__ = ["Contacts", "contact_geometry", "point_compliance"]


@pytree_dataclass
class Contacts:
    """The contact problem of one step, frozen at the configuration where it is posed, in
    Jacobian form: a point's relative velocity along its frame row m is
    ``e_m . (v_q - v_p) + g_q,m . w_q - g_p,m . w_p`` with ``g = arm x e_m``, the arms from the
    centroids to the point (for a face point, the midpoint of its two copies).

    The rows are component tuples (``dynamics.vec``: the solver's loop reads every component as a
    contiguous array, which XLA:CPU vectorises, and the reverse pass adds their cotangents
    without padding them back into stacked arrays), indexed ``rows[m][i]`` (row m, component
    i):

    Face points ``[b, k]``: ``face_frame`` (m rows n (, t, s) of the bond frame, components
    ``[b]``), ``face_ang`` (a pair, p then q, of m rows arm x e, components ``[b, k]``),
    ``face_gap``, ``face_rho``, ``face_mask``.
    Wall points ``[w]``: ``wall_frame`` and ``wall_ang`` (m rows, components ``[w]``),
    ``wall_gap``, ``wall_speed`` (of the wall along its normal), ``wall_rho``, ``wall_mask``.
    ``dashpots``: the implicit bond dashpots' rows of the same solve (``dynamics.dashpots``), or None.
    ``face_compliance [b, k]``: with compliant contacts (``Scene.contact_stiffness``), each
    face point's ``beta / (theta dt^2 K)``, K its stiffness (``dynamics.solver``); None for rigid ones.

    Impulses come as a tuple ``(face [m, b, k], wall [m, w])``, with ``bond [c, b]`` third
    when there are dashpot rows.
    """

    face_frame: tuple
    face_ang: tuple
    face_gap: jnp.ndarray
    face_rho: jnp.ndarray
    face_mask: jnp.ndarray
    wall_frame: tuple
    wall_ang: tuple
    wall_gap: jnp.ndarray
    wall_speed: jnp.ndarray
    wall_rho: jnp.ndarray
    wall_mask: jnp.ndarray
    dashpots: object = None
    face_compliance: object = None


def point_compliance(scene, k_n, bond_area, bond_length, points, dt):
    """The compliance of each contact point of a face with compliant contacts
    (``Scene.contact_stiffness``): the face's ``points`` together as stiff as
    ``contact_stiffness`` x its bond's normal stiffness, in the units of the solver's rows
    (per impulse, over theta dt^2, scaled by the overlap correction of the "gap" law). Arrays
    of any broadcastable shapes, numpy (the host's Jacobi step) or JAX (the step)."""
    k_face = scene.contact_stiffness * k_n * bond_area / bond_length
    beta = scene.contact_correction if scene.contact_law == "gap" else 1.0
    return beta * points / (scene.theta * dt**2 * k_face)


def contact_geometry(model, params, scene, displacement, rotation, bond_frame, time, inv_inertia):
    """Gaps, frames, arms and Jacobi steps of every contact point in a configuration.

    Args:
        displacement ``[n, 3]``, rotation ``[n, 4]``: the configuration.
        bond_frame: the bond frames there (rows n, t, s, components ``[b]``; shared by the
            face points).
        time: the time of the configuration (positions the moving walls).
        inv_inertia: world-frame inverse inertia there (rows, components ``[n]``, or ``[n, 3, 3]``).
    """
    m_f = 3 if scene.cell_friction else 1
    m_w = 3 if scene.wall_friction else 1
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    inv_mass = 1.0 / model.mass
    points = vec.sum_axis(model.face_mask.astype(inv_mass.dtype), axis=1)[:, None]

    inv_i = vec.rows(inv_inertia)

    def on_faces(v):
        return vec.each(lambda c: c[:, None], v)

    rp, rq = on_faces(vec.at(rotation, p)), on_faces(vec.at(rotation, q))
    dp, dq = on_faces(vec.at(displacement, p)), on_faces(vec.at(displacement, q))
    ip, iq = (tuple(on_faces(vec.at(row, cells)) for row in inv_i) for cells in (p, q))
    arm0 = model.face_arm
    change = (rot.rotate_minus_identity(rp, arm0[:, :, 0]), rot.rotate_minus_identity(rq, arm0[:, :, 1]))
    arm = (vec.add(arm0[:, :, 0], change[0]), vec.add(arm0[:, :, 1], change[1]))
    sep = vec.add(vec.sub(dq, dp), vec.sub(change[1], change[0]))
    frame = tuple(on_faces(bond_frame[m]) for m in range(m_f))
    face_gap = vec.dot(sep, frame[0])
    # Each point's impulse acts at the midpoint of its two copies (its relative velocity there is
    # the slip of the friction rows), and the normal row is the gap's exact rate: the gap turns
    # with the frame, the pair's mean rotation, whose angular velocity is A w_p + B w_q
    # (rotation.mean_rotation_rate; A = B = I/2 when the cells turn alike, which the midpoint
    # arms already carry). Rows that missed the turn, dn/dt . sep, let each overlap correction
    # feed energy into a cell that has turned and moved apart after its bonds broke (the late
    # divergence, benchmarks/late_divergence.py).
    half = vec.scale(0.5, sep)
    arm = (vec.add(arm[0], half), vec.sub(arm[1], half))
    ang = [[vec.cross(arm[s], e) for e in frame] for s in (0, 1)]
    turn = vec.cross(frame[0], sep)
    weight, half_turn = rot.mean_rotation_rate(rp, rq), vec.scale(0.5, turn)
    ang[0][0] = vec.sub(ang[0][0], vec.sub(rot.rate_adjoint(weight[0], turn), half_turn))
    ang[1][0] = vec.add(ang[1][0], vec.sub(rot.rate_adjoint(weight[1], turn), half_turn))
    ang = tuple(tuple(rows) for rows in ang)
    face_w = (inv_mass[p] + inv_mass[q])[:, None] + sum(
        vec.dot(ang[s][0], vec.matvec(inv_s, ang[s][0])) for s, inv_s in ((0, ip), (1, iq)))

    c = model.wall_cell
    rc, dc, ic = vec.at(rotation, c), vec.at(displacement, c), tuple(vec.at(row, c) for row in inv_i)
    w_change = rot.rotate_minus_identity(rc, model.wall_arm)
    w_arm = vec.add(model.wall_arm, w_change)
    w_normal = model.wall_normal[model.wall_index]
    speed = params.velocity * model.wall_moving[model.wall_index]
    wall_gap = model.wall_gap0 + vec.dot(vec.add(dc, w_change), w_normal) - speed * time
    tangents = model.wall_tangents[model.wall_index]
    wall_frame = tuple(vec.parts(e) for e in (w_normal, tangents[:, 0], tangents[:, 1])[:m_w])
    wall_ang = tuple(vec.cross(w_arm, e) for e in wall_frame)
    wall_w = inv_mass[c] + vec.dot(wall_ang[0], vec.matvec(ic, wall_ang[0]))
    face_d = face_w * points
    compliance = None
    if scene.contact_stiffness is not None:
        compliance = jnp.broadcast_to(point_compliance(scene, params.k_n, model.bond_area[:, None],
                                                       model.bond_length[:, None], points, model.dt),
                                      face_gap.shape)
        face_d = face_d + compliance
    return Contacts(
        face_compliance=compliance,
        face_frame=tuple(bond_frame[:m_f]),
        face_ang=ang,
        face_gap=face_gap,
        # A padded face has no points (face_d = 0): a finite step keeps reverse mode NaN-free.
        face_rho=model.jacobi_step / jnp.where(points > 0, face_d, 1.0),
        face_mask=model.face_mask,
        wall_frame=wall_frame,
        wall_ang=wall_ang,
        wall_gap=wall_gap,
        wall_speed=speed,
        wall_rho=model.jacobi_step / (wall_w * model.wall_multiplicity),
        wall_mask=model.wall_mask,
    )


def _weighted(weights, rows):
    """``[3, ...]`` ``sum_m weights[m] rows[m][i]``: impulse components onto frame rows."""
    return jnp.stack([sum(weights[m] * rows[m][i] for m in range(len(weights))) for i in range(3)])


def impulses_to_cells(model, contacts: Contacts, impulses):
    """Net ``[n, 6]`` (impulse, angular impulse) on the cells, in one scatter.

    Face and bond impulses act on q (minus on p); wall impulses on the cell.
    """
    n = model.mass.shape[0]
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    pf = impulses[0] * contacts.face_mask
    lin = _weighted(vec.sum_axis(pf, axis=2), contacts.face_frame)  # [3, b]
    ang = jnp.stack([vec.sum_axis(_weighted(pf, contacts.face_ang[s]), axis=2) for s in (0, 1)])  # [2, 3, b]
    if contacts.dashpots is not None:
        rows = contacts.dashpots
        pb = impulses[2] * rows.mask
        lin = lin + _weighted(pb, rows.frame)
        ang = ang + jnp.stack([_weighted(pb, rows.ang[s]) for s in (0, 1)])
    pw = impulses[1] * contacts.wall_mask
    values = jnp.concatenate([
        jnp.concatenate([lin, ang[1]]).T,
        -jnp.concatenate([lin, ang[0]]).T,
        jnp.concatenate([_weighted(pw, contacts.wall_frame), _weighted(pw, contacts.wall_ang)]).T,
    ])
    index = jnp.concatenate([q, p, model.wall_cell])
    return vec.scatter_add(values, index, n)


def relative_velocities(model, contacts: Contacts, velocity6):
    """Relative velocities in the rows' frames, from ``velocity6 [n, 6]`` (v, w): a tuple like
    the impulses, ``([m, b, k]`` (q minus p), ``[m, w]`` (cell minus wall) ``(, [c, b]))``."""
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    # Rows gathered, then turned component-major (a gather of columns is slower).
    vp, vq = velocity6[p].T, velocity6[q].T  # [6, b]
    dv = vq[:3] - vp[:3]

    g = contacts.face_ang
    u_face = jnp.stack([
        sum(contacts.face_frame[m][i] * dv[i] for i in range(3))[:, None]
        + sum(g[1][m][i] * vq[3 + i][:, None] - g[0][m][i] * vp[3 + i][:, None] for i in range(3))
        for m in range(len(contacts.face_frame))
    ])
    vc = velocity6[model.wall_cell].T
    u_wall = jnp.stack([
        sum(contacts.wall_frame[m][i] * vc[i] + contacts.wall_ang[m][i] * vc[3 + i] for i in range(3))
        for m in range(len(contacts.wall_frame))
    ])
    u_wall = u_wall.at[0].add(-contacts.wall_speed)
    if contacts.dashpots is None:
        return u_face, u_wall
    d = contacts.dashpots
    u_bond = jnp.stack([
        sum(d.frame[c][i] * dv[i] + d.ang[1][c][i] * vq[3 + i] - d.ang[0][c][i] * vp[3 + i] for i in range(3))
        for c in range(len(d.frame))
    ])
    return u_face, u_wall, u_bond
