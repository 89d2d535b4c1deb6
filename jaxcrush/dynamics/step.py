"""One Moreau-Jean time step (device side, pure JAX).

With theta in [0.5, 1] the step is a drift-kick-drift splitting:

1. drift to the middle configuration ``q_m = q + (1 - theta) dt v`` (finite rotations);
2. bonds at ``q_m`` (explicit, with the start-of-step velocities for the dashpots): break
   the overloaded ones, then the free velocities ``v_free = v + dt M^-1 F`` (with the
   gyroscopic term);
3. contacts posed at ``q_m``: projected Jacobi for the impulses P, warm-started from the
   previous step, and ``v+ = v_free + M^-1 H P`` (with implicit dashpots, ``dynamics.dashpots``,
   their impulses are rows of the same solve and step 2 has the springs only; with implicit
   springs those rows also carry the springs' change over the step, linearised);
4. drift ``q+ = q_m + theta dt v+``.

theta = 1 is symplectic Euler for the bonds and theta = 1/2 the Stormer-Verlet drift-kick-
drift; both are stable below the limit of ``model.stability``. With implicit springs and theta
= 1 the bonds' step is backward Euler, stable at any dt (``Scene.bond_springs``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import rotation as rot
from . import vec
from .pytree import pytree_dataclass
from .bonds import bond_geometry, bond_row_eta, bond_update, seed_vector
from .contacts import contact_geometry, relative_velocities
from .dashpots import dashpot_rows
from .solver import solve_contacts
from .state import State

__all__ = ["Posed", "StepInfo", "pose", "step", "world_tensor"]


@pytree_dataclass
class StepInfo:
    """Per-step diagnostics: ``wall_impulse [n_walls, 3]`` (world frame, on the grain),
    ``iterations``, ``residual``, ``penetration`` (largest predicted overlap at the end of
    the step, >= 0)."""

    wall_impulse: jnp.ndarray
    iterations: jnp.ndarray
    residual: jnp.ndarray
    penetration: jnp.ndarray


def world_tensor(rotation, tensor):
    """``R T R^T`` (rows, components ``[n]``): a reference-frame tensor ``T [n, 3, 3]`` in the
    configuration ``rotation [n, 4]``."""
    r = rot.matrix(rotation)
    return vec.matmul(vec.matmul(r, tensor), vec.transpose(r))


def _drift(state_u, state_q, v, w, h):
    return state_u + h * v, rot.integrate(state_q, w, h)


@pytree_dataclass
class Posed:
    """The contact problem of one step, posed at the middle configuration (steps 1-3 of the
    module docstring before the solve): ``contacts``, the free velocities ``v_free`` and
    ``w_free [n, 3]``, the world-frame ``inv_inertia`` (rows, components ``[n]``), the warm
    start ``start`` (impulses, as ``solve_contacts`` takes them), and what the rest of the step
    needs from the bonds: the middle configuration ``disp_m [n, 3]``, ``rot_m [n, 4]``, the
    bond forces ``force`` and ``torque [n, 3]``, ``intact``, ``broken_now``, ``mode`` ``[b]``,
    ``damping_power``, ``released`` (scalars) and ``damage [b]``."""

    contacts: object
    v_free: jnp.ndarray
    w_free: jnp.ndarray
    inv_inertia: tuple
    start: tuple
    disp_m: jnp.ndarray
    rot_m: jnp.ndarray
    force: jnp.ndarray
    torque: jnp.ndarray
    intact: jnp.ndarray
    broken_now: jnp.ndarray
    mode: jnp.ndarray
    damping_power: jnp.ndarray
    released: jnp.ndarray
    damage: jnp.ndarray


def pose(scene, model, params, state: State) -> Posed:
    """Steps 1-3 of the module docstring up to the contact solve: the drift to the middle
    configuration, the bonds there and the contact problem of the step."""
    dt = model.dt
    theta = scene.theta
    v, w = state.velocity, state.angular_velocity

    # The named scopes mark the stages of a step in the compiled program's operation names
    # (benchmarks/solver_cost.py --rest times them).
    with jax.named_scope("drift"):
        disp_m, rot_m = _drift(state.displacement, state.rotation, v, w, (1.0 - theta) * dt)
        # Materialised once: XLA would otherwise fuse the drift (its cos and sin) into every
        # per-component gather of it and recompute it per bond and face point (measurably slower
        # in forward mode, benchmarks/RESULTS.md, "Component tuples").
        disp_m, rot_m = jax.lax.optimization_barrier((disp_m, rot_m))
    time_m = (state.step + (1.0 - theta)) * dt

    with jax.named_scope("bonds"):
        geometry = bond_geometry(model, disp_m, rot_m)
        force, torque, intact, broken_now, mode, damping_power, released, damage = bond_update(
            model, params, scene, state, geometry, rot_m, v, w
        )
    with jax.named_scope("free_velocities"):
        inertia = world_tensor(rot_m, model.inertia)
        inv_inertia = world_tensor(rot_m, model.inv_inertia)
        gyro = vec.join(vec.cross(w, vec.matvec(inertia, w)))
        v_free = v + dt * force / model.mass[:, None]
        if scene.gravity is not None:
            v_free = v_free + dt * jnp.asarray(scene.gravity, v.dtype)
        w_free = w + dt * vec.join(vec.matvec(inv_inertia, torque - gyro))

    with jax.named_scope("contact_geometry"):
        contacts = contact_geometry(model, params, scene, disp_m, rot_m, geometry[0], time_m, inv_inertia)
    start = (state.face_impulse, state.wall_impulse)
    if scene.bond_damping == "implicit":
        with jax.named_scope("dashpot_rows"):
            eta, _ = bond_row_eta(model, params, scene)
            if scene.bond_breakage == "smooth":
                eta = eta * (1.0 - damage)[:, None]
            arm = tuple(vec.add(model.bond_arm[:, s], geometry[2][s]) for s in (0, 1))
            seed = None
            if scene.bond_forces == "energy":
                seed = seed_vector(model, geometry[3])
            contacts = contacts.replace(dashpots=dashpot_rows(model, scene, geometry[0], arm, eta, intact,
                                                              inv_inertia, seed))
        start = start + (state.bond_impulse,)
    if not scene.solver.warm_start:
        start = tuple(jnp.zeros_like(s) for s in start)
    return Posed(contacts=contacts, v_free=v_free, w_free=w_free, inv_inertia=inv_inertia, start=start,
                 disp_m=disp_m, rot_m=rot_m, force=force, torque=torque, intact=intact, broken_now=broken_now,
                 mode=mode, damping_power=damping_power, released=released, damage=damage)


def step(scene, model, params, state: State, remat: bool = False):
    """Advance ``state`` by one time step ``model.dt``; returns ``(state, StepInfo)``.
    ``remat``: checkpoint the contact solver's iterations (for reverse mode)."""
    dt = model.dt
    theta = scene.theta
    n_walls = len(scene.walls)
    v, w = state.velocity, state.angular_velocity
    posed = pose(scene, model, params, state)
    contacts, disp_m, rot_m = posed.contacts, posed.disp_m, posed.rot_m
    force, torque, intact, damage = posed.force, posed.torque, posed.intact, posed.damage
    with jax.named_scope("solve"):
        impulses, v_new, w_new, iters, res = solve_contacts(
            model, contacts, params, scene, posed.v_free, posed.w_free, posed.inv_inertia, posed.start, dt, remat
        )
    pf, pw = impulses[:2]

    disp_new, rot_new = _drift(disp_m, rot_m, v_new, w_new, theta * dt)

    # Energy bookkeeping. The step changes the kinetic energy by (dt F + H P) . (v + v+) / 2;
    # the impulse part, P . (u + u+) / 2 (absolute velocities, start and end of the step), is
    # the walls' work plus minus the contact dissipation. (Measuring it from the free
    # velocities instead would count the bond kick that a static contact cancels every
    # step, dt^2 F M^-1 F / 2, as dissipation.)
    u0 = relative_velocities(model, contacts, jnp.concatenate([v, w], axis=1))
    u1 = relative_velocities(model, contacts, jnp.concatenate([v_new, w_new], axis=1))
    powers = [p * (a + b) for p, a, b in zip(impulses, u0, u1)]
    if scene.bond_springs == "implicit":
        # Only the dashpots' share of a bond row dissipates; the springs' share is elastic work.
        eta_rows, eta = bond_row_eta(model, params, scene)
        powers[2] = powers[2] * jnp.where(eta_rows > 0, eta / jnp.where(eta_rows > 0, eta_rows, 1.0), 0.0).T
    contact_loss = -0.5 * sum(jnp.sum(p) for p in powers)
    uf1, uw1 = u1[:2]
    work = jnp.sum(pw[0] * contacts.wall_speed)
    if scene.gravity is not None:
        g = jnp.asarray(scene.gravity, v.dtype)
        work = work + 0.5 * dt * jnp.sum(model.mass * vec.dot(v + v_new, g))
    jw = vec.join(vec.combine(pw.T, contacts.wall_frame))  # [w, 3]
    wall_impulse = jnp.zeros((n_walls, 3), jw.dtype).at[model.wall_index].add(jw)
    end_gap = jnp.concatenate([
        jnp.where(model.face_mask, contacts.face_gap + theta * dt * uf1[0], jnp.inf).ravel(),
        jnp.where(model.wall_mask, contacts.wall_gap + theta * dt * uw1[0], jnp.inf),
    ])
    penetration = jnp.maximum(-jnp.min(end_gap, initial=jnp.inf), 0.0)

    bad = jnp.array([
        ~jnp.isfinite(jnp.sum(v_new)), ~jnp.isfinite(jnp.sum(w_new)),
        ~jnp.isfinite(jnp.sum(pf) + jnp.sum(pw)), ~jnp.isfinite(jnp.sum(disp_new)),
        ~jnp.isfinite(jnp.sum(force) + jnp.sum(torque)),
    ])
    first_bad = jnp.where(jnp.any(bad), jnp.argmax(bad) + 1, 0).astype(jnp.int32)
    new_bad = (state.bad_step < 0) & (first_bad > 0)

    new_state = state.replace(
        displacement=disp_new,
        rotation=rot_new,
        velocity=v_new,
        angular_velocity=w_new,
        bond_intact=intact,
        bond_damage=damage,
        bond_break_step=jnp.where(posed.broken_now, state.step, state.bond_break_step),
        bond_break_mode=jnp.where(posed.broken_now, posed.mode, state.bond_break_mode),
        face_impulse=pf,
        wall_impulse=pw,
        bond_impulse=impulses[2] if len(impulses) > 2 else state.bond_impulse,
        step=state.step + 1,
        work=state.work + work,
        dissipated=state.dissipated + dt * posed.damping_power + contact_loss + posed.released,
        bad_step=jnp.where(new_bad, state.step, state.bad_step),
        bad_quantity=jnp.where(new_bad, first_bad, state.bad_quantity),
    )
    return new_state, StepInfo(wall_impulse=wall_impulse, iterations=iters, residual=res, penetration=penetration)
