"""Cohesive bonds between the seeds of neighbouring cells (device side).

Each bond is a normal and (in case A) two tangential spring-dashpots between the cohesion
points, the seeds x^c_p and x^c_q. Its frame (n, t, s) is the reference frame (n0 along the
seed-seed line, normal to the shared face) carried by the mean rotation of the two cells, so
a rigid motion of the pair creates no force (objectivity). With d = x^c_q - x^c_p:

    Delta_n = d . n - l0,   Delta_t = d . t,   Delta_s = d . s,
    F_i = -k_i Delta_i - eta_i U_i  on q (and -F on p),  k_i = k_i* S / l0,  eta_i = 2 xi sqrt(k_i m_red),

with U the relative velocity of the cohesion points (paper, "Discrete numerical model"; the
paper writes the force on p with n from q to p, the same physics). A bond breaks, for good,
once k_n* Delta_n >= l0 sigma_n (tension), or k_t* |Delta_t| >= l0 sigma_t, or
k_t* |Delta_s| >= l0 sigma_t (shear), i.e. at Delta_max = l0 sigma / k*.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import rotation as rot
from . import vec
from .state import SHEAR_S, SHEAR_T, TENSION

__all__ = ["bond_geometry", "bond_stretch", "bond_update", "dashpot_eta", "bond_row_eta", "elastic_energy",
           "seed_vector", "stretch_at"]


def bond_geometry(model, displacement, rotation):
    """Frames and arms of every bond in the configuration (displacement ``[n, 3]``, rotation
    ``[n, 4]``), as component tuples (``dynamics.vec``) of ``[b]`` arrays.

    Returns:
        ``frame`` (rows n, t, s), ``frame_change`` (= frame - frame0, rows), ``arm_change``
        (``(R - I) arm0`` for p and q: a pair of vectors) and ``delta`` (= d - l0 n0: the
        change of the seed-seed vector).
    """
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    rp, rq = vec.at(rotation, p), vec.at(rotation, q)
    mid = rot.mean_rotation(rp, rq)
    frame0 = model.bond_frame
    frame_change = tuple(rot.rotate_minus_identity(mid, frame0[:, m]) for m in range(3))
    frame = tuple(vec.add(frame0[:, m], frame_change[m]) for m in range(3))
    arm_change = (rot.rotate_minus_identity(rp, model.bond_arm[:, 0]),
                  rot.rotate_minus_identity(rq, model.bond_arm[:, 1]))
    shift = vec.sub(vec.at(displacement, q), vec.at(displacement, p))
    delta = vec.add(shift, vec.sub(arm_change[1], arm_change[0]))
    return frame, frame_change, arm_change, delta


def bond_stretch(model, frame, frame_change, delta, n_comp: int):
    """``[b, n_comp]`` relative displacements (Delta_n, Delta_t, Delta_s)[:n_comp].

    Written as ``l0 n0 . (frame - frame0) + delta . frame`` so that nothing of size l0
    cancels (float32 keeps the precision of the small stretches).
    """
    n0 = model.bond_frame[:, 0]
    return jnp.stack([model.bond_length * vec.dot(n0, frame_change[m]) + vec.dot(delta, frame[m])
                      for m in range(n_comp)], axis=1)


def _stiffness(model, params, n_comp):
    k_star = jnp.stack([jnp.broadcast_to(params.k_n, model.bond_length.shape),
                        jnp.broadcast_to(params.k_t, model.bond_length.shape),
                        jnp.broadcast_to(params.k_t, model.bond_length.shape)], axis=1)[:, :n_comp]
    return k_star, k_star * (model.bond_area / model.bond_length)[:, None]


def dashpot_eta(model, params, n_comp):
    """``[b, n_comp]`` dashpot coefficients ``eta = 2 xi sqrt(k m_red)``."""
    _, k = _stiffness(model, params, n_comp)
    return 2.0 * params.damping * jnp.sqrt(k * model.bond_mred[:, None])


def bond_row_eta(model, params, scene):
    """``(eta_rows, eta) [b, n_comp]``: the coefficient of the implicit bond rows of the contact
    solve (``dynamics.dashpots``, admittance ``dt eta_rows``) and the dashpots' part of it.
    ``eta_rows = eta`` with explicit springs; with ``scene.bond_springs == "implicit"`` it adds
    ``theta dt k``, the springs' stiffness over the part of the step that moves the
    configuration (the end-of-step spring force ``F(q_m) - k theta dt U+`` to first order)."""
    n_comp = 3 if scene.bond_tangential else 1
    eta = dashpot_eta(model, params, n_comp)
    if scene.bond_springs != "implicit":
        return eta, eta
    _, k = _stiffness(model, params, n_comp)
    return eta + scene.theta * model.dt * k, eta


def elastic_energy(model, params, stretch, intact, n_comp, damage=None):
    """``0.5 sum (1 - D) k Delta^2`` over the intact bonds (``damage`` D ``[b]``, or none)."""
    _, k = _stiffness(model, params, n_comp)
    energy = jnp.where(intact[:, None], k * stretch**2, 0.0)
    if damage is not None:
        energy = energy * (1.0 - damage)[:, None]
    return 0.5 * jnp.sum(energy)


def damage_ramp(ratio, width):
    """The smooth model's damage ``D(r)``: 0 below ``r = 1 - width/2``, 1 above
    ``1 + width/2``, the C1 smoothstep ``3t^2 - 2t^3`` between (``r`` the load over the
    strength); the brittle step at ``r = 1`` as ``width -> 0``."""
    t = jnp.clip((ratio - 1.0) / width + 0.5, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _strength(model, params, n_comp):
    sigma = jnp.stack([jnp.broadcast_to(params.sigma_n, model.bond_length.shape),
                       jnp.broadcast_to(params.sigma_t, model.bond_length.shape),
                       jnp.broadcast_to(params.sigma_t, model.bond_length.shape)], axis=1)
    return sigma[:, :n_comp]


def seed_vector(model, delta):
    """The seed-seed vectors ``d = l0 n0 + delta`` (a vector of ``[b]``) from ``bond_geometry``'s
    ``delta``."""
    return vec.add(vec.scale(model.bond_length, vec.parts(model.bond_frame[:, 0])), delta)


def _stretch_rows(model, rotation, frame, arm, seed, n_comp):
    """The energy form's stretch rates as rows: ``dDelta_m/dt = e_m . (v_q - v_p) + ang_q,m . w_q
    - ang_p,m . w_p`` with ``ang_q,m = arm_q x e_m + B^T (e_m x d)`` and ``ang_p,m = arm_p x e_m -
    A^T (e_m x d)``, the frame's turn with the pair's mean rotation, whose angular velocity is
    ``A w_p + B w_q`` exactly (``rotation.mean_rotation_rate``): the gradient of ``bond_stretch``
    in the displacements and world-frame spins, in closed form. Returns ``(e, ang_p, ang_q)``,
    ``n_comp`` rows each."""
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    weight = rot.mean_rotation_rate(vec.at(rotation, p), vec.at(rotation, q))
    e = tuple(frame[:n_comp])
    turn = tuple(vec.cross(row, seed) for row in e)
    ang_p = tuple(vec.sub(vec.cross(arm[0], row), rot.rate_adjoint(weight[0], t)) for row, t in zip(e, turn))
    ang_q = tuple(vec.add(vec.cross(arm[1], row), rot.rate_adjoint(weight[1], t)) for row, t in zip(e, turn))
    return e, ang_p, ang_q


def stretch_at(model, displacement, rotation, n_comp: int):
    """``[b, n_comp]`` bond stretches of a configuration."""
    frame, frame_change, _, delta = bond_geometry(model, displacement, rotation)
    return bond_stretch(model, frame, frame_change, delta, n_comp)


def bond_update(model, params, scene, state, geometry, rotation, velocity, angular_velocity):
    """Break overloaded bonds and compute the forces of the intact ones.

    Args:
        geometry: ``bond_geometry(...)`` of the configuration (displacement ``[n, 3]``,
            ``rotation [n, 4]``) where the forces are evaluated.
        velocity, angular_velocity: ``[n, 3]`` velocities for the dashpots (with
            ``scene.bond_damping == "implicit"`` the dashpots are left to the contact solve,
            ``dynamics.dashpots``, and only the springs act here).

    With ``scene.bond_forces == "energy"`` the springs act through the exact gradient of the
    bond energy 0.5 sum k Delta^2 and the dashpots through the rates dDelta/dt (a Rayleigh
    dissipation function): conservative, and angular momentum is conserved. With "points"
    the forces F = -(k Delta + eta U) act at the cohesion points only, as the paper writes
    them; with tangential components their couple about the pair does not vanish, so that
    variant is neither conservative nor angular-momentum conserving.

    With ``scene.bond_breakage == "smooth"`` a bond's springs and dashpots carry ``1 - D``
    of their force, the damage ``D = max over time of damage_ramp(r, Params.break_width)``
    (irreversible; ``r`` the largest load-to-strength ratio of its components), and the bond
    breaks (is counted broken, mode: the component with the largest ratio) once D = 1.

    Returns:
        ``force [n, 3]``, ``torque [n, 3]`` on the cells, the new ``intact [b]``,
        ``broken_now [b]``, ``mode [b]`` (of the bonds broken now), ``damping_power``,
        ``released`` (elastic energy of the bonds broken now, or lost to damage) and the new
        ``damage [b]`` (the state's, unchanged, in brittle scenes).
    """
    n_comp = 3 if scene.bond_tangential else 1
    frame, frame_change, arm_change, delta = geometry
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    n = model.mass.shape[0]
    stretch = bond_stretch(model, frame, frame_change, delta, n_comp)
    arm = tuple(vec.add(model.bond_arm[:, s], arm_change[s]) for s in (0, 1))
    if scene.bond_forces == "energy":
        e, ang_p, ang_q = _stretch_rows(model, rotation, frame, arm, seed_vector(model, delta), n_comp)
        if scene.bond_damping == "explicit":
            dv = vec.sub(vec.at(velocity, q), vec.at(velocity, p))
            wp, wq = vec.at(angular_velocity, p), vec.at(angular_velocity, q)
            rate = jnp.stack([vec.dot(e[m], dv) + vec.dot(ang_q[m], wq) - vec.dot(ang_p[m], wp)
                              for m in range(n_comp)], axis=1)
    else:
        if scene.bond_damping == "explicit":
            def point_velocity(cells, s):
                return vec.add(vec.at(velocity, cells), vec.cross(vec.at(angular_velocity, cells), arm[s]))

            rel_v = vec.sub(point_velocity(q, 1), point_velocity(p, 0))
            rate = jnp.stack([vec.dot(rel_v, frame[m]) for m in range(n_comp)], axis=1)
    k_star, k = _stiffness(model, params, n_comp)
    # Stress-based test k* Delta / l0 >= sigma: no division, so k_t* = 0 never breaks.
    load = k_star * jnp.concatenate([stretch[:, :1], jnp.abs(stretch[:, 1:])], axis=1)
    capacity = model.bond_length[:, None] * _strength(model, params, n_comp)
    smooth = scene.bond_breakage == "smooth"
    if smooth:
        ratio = load / capacity
        largest = jnp.max(ratio, axis=1)
        damage = jnp.where(state.bond_intact, jnp.maximum(state.bond_damage, damage_ramp(largest, params.break_width)),
                           1.0)
        over = ratio >= largest[:, None]
        broken_now = state.bond_intact & (damage >= 1.0)
    else:
        damage = state.bond_damage
        over = load >= capacity
        broken_now = state.bond_intact & jnp.any(over, axis=1)
    intact = state.bond_intact & ~broken_now
    mode = jnp.where(over[:, 0], TENSION, SHEAR_T)
    if scene.bond_tangential:
        mode = jnp.where(over[:, 0] | over[:, 1], mode, SHEAR_S)
    explicit = scene.bond_damping == "explicit"
    if explicit:
        eta = dashpot_eta(model, params, n_comp)
        tension = jnp.where(intact[:, None], k * stretch + eta * rate, 0.0)
    else:
        tension = jnp.where(intact[:, None], k * stretch, 0.0)
    if smooth:
        tension = tension * (1.0 - damage)[:, None]
    f = vec.scale(-1.0, vec.combine(tension, frame[:n_comp]))
    if scene.bond_forces == "energy":
        # Minus the energy's gradient: the rows above transposed onto the tensions.
        torque_q = vec.scale(-1.0, vec.combine(tension, ang_q))
        torque_p = vec.combine(tension, ang_p)
    else:
        torque_q, torque_p = vec.cross(arm[1], f), vec.scale(-1.0, vec.cross(arm[0], f))
    # Rows [2b, 6] of (force, torque) components, on q then on p.
    both = vec.scatter_add(jnp.concatenate([vec.join(f + torque_q), vec.join(vec.scale(-1.0, f) + torque_p)]),
                           jnp.concatenate([q, p]), n)
    force, torque = both[:, :3], both[:, 3:]
    if smooth:
        health = (1.0 - damage)[:, None]
        damping_power = jnp.sum(jnp.where(intact[:, None], health * eta * rate**2, 0.0)) if explicit else 0.0
        lost = jnp.where(state.bond_intact, damage - state.bond_damage, 0.0)
        released = 0.5 * jnp.sum(lost[:, None] * k * stretch**2)
    else:
        damping_power = jnp.sum(jnp.where(intact[:, None], eta * rate**2, 0.0)) if explicit else 0.0
        released = 0.5 * jnp.sum(jnp.where(broken_now[:, None], k * stretch**2, 0.0))
    return force, torque, intact, broken_now, mode, damping_power, released, damage
