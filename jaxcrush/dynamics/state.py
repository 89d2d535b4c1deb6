"""The evolving state of one sample (a pytree of device arrays)."""

from __future__ import annotations

import jax.numpy as jnp

from .pytree import pytree_dataclass

__all__ = ["State", "initial_state"]

# Bond break modes.
TENSION, SHEAR_T, SHEAR_S = 0, 1, 2
# Codes for the first non-finite quantity (State.bad_quantity).
BAD_NAMES = {1: "cell velocity", 2: "cell angular velocity", 3: "contact impulse", 4: "cell displacement",
             5: "bond force"}


@pytree_dataclass
class State:
    """Displacements from the reference configuration (not absolute positions), so that
    float32 keeps the precision of the small motions.

    Attributes:
        displacement: ``[n, 3]`` centroid displacement u = x_b - x_b0.
        rotation: ``[n, 4]`` unit quaternion (w, x, y, z) from the reference orientation.
        velocity: ``[n, 3]``; ``angular_velocity``: ``[n, 3]`` (world frame).
        bond_intact: ``[b]`` bool; ``bond_damage``: ``[b]`` the smooth model's damage D in
        [0, 1] (``[0]`` in brittle scenes); ``bond_break_step``: ``[b]`` int32, -1 while intact;
        ``bond_break_mode``: ``[b]`` int32 (0 tension, 1 shear t, 2 shear s; -1 intact).
        face_impulse: ``[m, b, k]`` last step's impulses at the face points (m = 1 normal, or
            3 = n, t, s with cell friction; component-major like ``dynamics.contacts.Contacts``): the
            warm start.
        wall_impulse: ``[m, w]`` likewise at the wall points.
        bond_impulse: ``[c, b]`` last step's implicit dashpot impulses (c = 3 in case A, 1 in
            case B; c = 0 with explicit dashpots).
        step: int32 number of steps taken.
        work: external work done on the grain (by the walls, and gravity if any).
        dissipated: energy dissipated by bond damping, contacts and bond breakage.
        bad_step: int32 first step at which a non-finite value appeared (-1: none);
        ``bad_quantity``: int32 code of that quantity (``BAD_NAMES``).
    """

    displacement: jnp.ndarray
    rotation: jnp.ndarray
    velocity: jnp.ndarray
    angular_velocity: jnp.ndarray
    bond_intact: jnp.ndarray
    bond_damage: jnp.ndarray
    bond_break_step: jnp.ndarray
    bond_break_mode: jnp.ndarray
    face_impulse: jnp.ndarray
    wall_impulse: jnp.ndarray
    bond_impulse: jnp.ndarray
    step: jnp.ndarray
    work: jnp.ndarray
    dissipated: jnp.ndarray
    bad_step: jnp.ndarray
    bad_quantity: jnp.ndarray


def initial_state(model, scene) -> State:
    """The grain at rest in its reference configuration, every real bond intact."""
    dtype = jnp.dtype(scene.dtype)
    n = model.mass.shape[-1]
    b, k = model.face_mask.shape[-2:]
    w = model.wall_cell.shape[-1]
    mf = 3 if scene.cell_friction else 1
    mw = 3 if scene.wall_friction else 1
    mb = (3 if scene.bond_tangential else 1) if scene.bond_damping == "implicit" else 0
    zero = jnp.zeros((), dtype)
    return State(
        displacement=jnp.zeros((n, 3), dtype),
        rotation=jnp.zeros((n, 4), dtype).at[:, 0].set(1.0),
        velocity=jnp.zeros((n, 3), dtype),
        angular_velocity=jnp.zeros((n, 3), dtype),
        bond_intact=jnp.asarray(model.bond_mask, bool),
        bond_damage=jnp.zeros((b,) if scene.bond_breakage == "smooth" else (0,), dtype),
        bond_break_step=jnp.full((b,), -1, jnp.int32),
        bond_break_mode=jnp.full((b,), -1, jnp.int32),
        face_impulse=jnp.zeros((mf, b, k), dtype),
        wall_impulse=jnp.zeros((mw, w), dtype),
        bond_impulse=jnp.zeros((mb, b), dtype),
        step=jnp.zeros((), jnp.int32),
        work=zero,
        dissipated=zero,
        bad_step=jnp.full((), -1, jnp.int32),
        bad_quantity=jnp.zeros((), jnp.int32),
    )
