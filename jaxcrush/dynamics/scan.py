"""Time series recorded every ``record_every`` steps (device side, pure and differentiable).

Wall forces are the momentum the walls transfer to the grain over each record interval,
divided by its duration: per-step impulses are spiky and not unique in the redundant rigid
contact network, while their interval sums balance (docs/model.md section 6).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from . import vec
from .bonds import bond_geometry, bond_stretch, elastic_energy
from .pytree import pytree_dataclass
from .solver import SOLUTION_NAME
from .step import step, world_tensor

__all__ = ["run_records", "kinetic_energy", "StopRule", "STOP_NAMES", "ENERGY_GROWTH"]

# Record field ``stop``: why the run stops at this record (0: it goes on; -1: a record after
# the stop, whose state is frozen). 4: a non-finite quantity; 5: kinetic energy created.
STOP_NAMES = {1: "force drop", 2: "max displacement", 3: "max steps", 4: "diverged", 5: "diverged"}
# A run whose time step is above the stability limit stops once its kinetic energy exceeds this
# multiple of the walls' work. Below the limit the records stay under 2.1 (case A: its bond
# forces create energy after breaks) and 0.23 (case B); above it, unstable explicit steps
# reach 25-760 (benchmarks/RESULTS.md, "Forced time steps").
ENERGY_GROWTH = 10.0


@pytree_dataclass
class StopRule:
    """The stop criteria of a run, checked on the device after every record (traced
    scalars: another run control does not recompile). At the first record where one holds,
    the state freezes: the records after it in the chunk repeat it with ``stop = -1``, and the
    chunk's final state is the state of that record, so that everything taken from a run
    describes the same moment.

    Attributes:
        loading: int32 index of the loading wall.
        fraction: force drop: bonds have broken and the loading force is below ``fraction``
            times its running maximum (0: never).
        max_displacement: the top displacement reaches this (less 1e-9 relative).
        max_steps: int32; the number of steps reaches this.
        peak: the running maximum of the loading force before this chunk.
        energy_growth: divergence: the kinetic energy exceeds this multiple of the walls'
            work (0: never; ``ENERGY_GROWTH`` for a time step above the stability limit, which
            can go wrong without producing a non-finite number).
    """

    loading: jnp.ndarray
    fraction: jnp.ndarray
    max_displacement: jnp.ndarray
    max_steps: jnp.ndarray
    peak: jnp.ndarray
    energy_growth: jnp.ndarray


def _stop_code(stop: StopRule, state, rec, peak):
    """``(code, peak)`` after one record (``STOP_NAMES``; 0: go on), in the priority divergence,
    force drop, max displacement, max steps."""
    force = rec["wall_normal_force"][stop.loading]
    peak = jnp.maximum(peak, force)
    broken = jnp.sum(rec["broken_count"]) > 0
    drop = (stop.fraction > 0) & broken & (peak > 0) & (force < stop.fraction * peak)
    far = rec["top_displacement"] >= stop.max_displacement * (1 - 1e-9)
    created = (stop.energy_growth > 0) & (rec["kinetic_energy"] > stop.energy_growth * jnp.abs(rec["work"]))
    code = jnp.where(state.bad_step >= 0, 4, jnp.where(created, 5, jnp.where(drop, 1, jnp.where(far, 2, jnp.where(
        state.step >= stop.max_steps, 3, 0)))))
    return code.astype(jnp.int32), peak

def kinetic_energy(model, state):
    inertia = world_tensor(state.rotation, model.inertia)
    lin = 0.5 * jnp.sum(model.mass * vec.dot(state.velocity, state.velocity))
    w = state.angular_velocity
    ang = 0.5 * jnp.sum(vec.dot(w, vec.matvec(inertia, w)))
    return lin + ang


def _record(scene, model, params, state, wall_impulse, iterations, residual, penetration, record_every):
    n_comp = 3 if scene.bond_tangential else 1
    frame, frame_change, _, delta = bond_geometry(model, state.displacement, state.rotation)
    stretch = bond_stretch(model, frame, frame_change, delta, n_comp)
    duration = record_every * model.dt
    normal = vec.dot(wall_impulse, model.wall_normal)
    tangential = wall_impulse - normal[:, None] * model.wall_normal
    time = state.step * model.dt
    broken = model.bond_mask & ~state.bond_intact
    counts = jnp.stack([jnp.sum(broken & (state.bond_break_mode == m)) for m in range(3)])
    return dict(
        time=time,
        top_displacement=params.velocity * time,
        wall_normal_force=normal / duration,
        wall_tangential_force=jnp.sqrt(vec.dot(tangential, tangential)) / duration,
        broken_count=counts.astype(jnp.int32),
        kinetic_energy=kinetic_energy(model, state),
        elastic_energy=elastic_energy(model, params, stretch, state.bond_intact, n_comp,
                                      state.bond_damage if scene.bond_breakage == "smooth" else None),
        dissipated_energy=state.dissipated,
        work=state.work,
        solver_iterations=iterations / record_every,
        solver_residual=residual,
        max_penetration=penetration,
    )


@functools.partial(jax.jit, static_argnames=("scene", "n_records", "record_every", "remat"))
def run_records(scene, model, params, state, n_records: int, record_every: int, remat: bool = False,
                stop: StopRule | None = None):
    """``n_records`` records of ``record_every`` steps each; returns ``(state, records)`` with
    every record field of leading size ``n_records``. With a ``stop`` rule the records have a
    field ``stop`` too and the state freezes at the first record where the rule holds.

    ``remat=True`` (for reverse mode) checkpoints each record, each step and each solver
    iteration: the backward pass keeps the state at every record boundary and, while it
    recomputes one record, at every step of it, and the solver's impulses at every iteration
    of one step at a time: memory ~ (n_records + record_every) states + one step's iterates,
    i.e. ~sqrt(steps) with record_every ~ sqrt(steps), for three extra forward passes. With
    ``Solver(derivative="implicit")`` the recomputed record also keeps each step's contact
    solution (memory + record_every impulses), and the steps' recomputation skips the solve.
    """
    n_walls = len(scene.walls)
    dtype = state.velocity.dtype

    def one_step(carry, _):
        st, imp, iters, res, pen = carry
        st, info = step(scene, model, params, st, remat)
        return (st, imp + info.wall_impulse, iters + info.iterations,
                jnp.maximum(res, info.residual), jnp.maximum(pen, info.penetration)), None

    if remat:
        # Keeping each step's contact solution (implicit derivative only: the unrolled one
        # needs every iterate) spares the backward pass the solver's iterations, for one
        # record's impulses of memory.
        one_step = jax.checkpoint(one_step, policy=jax.checkpoint_policies.save_only_these_names(SOLUTION_NAME))

    def one_record(st, _):
        zero = jnp.zeros((), dtype)
        init = (st, jnp.zeros((n_walls, 3), dtype), jnp.zeros((), jnp.int32), zero, zero)
        (st, imp, iters, res, pen), _ = jax.lax.scan(one_step, init, None, length=record_every)
        return st, _record(scene, model, params, st, imp, iters, res, pen, record_every)

    if remat:
        one_record = jax.checkpoint(one_record)
    if stop is None:
        return jax.lax.scan(one_record, state, None, length=n_records)

    def until_stop(carry, _):
        st, peak, stopped = carry
        new, rec = one_record(st, None)
        code, new_peak = _stop_code(stop, new, rec, peak)
        # The select sits outside the steps' loop: the steps compile as without a stop rule.
        st = jax.tree_util.tree_map(lambda old, nxt: jnp.where(stopped, old, nxt), st, new)
        rec["stop"] = jnp.where(stopped, -1, code)
        return (st, jnp.where(stopped, peak, new_peak), stopped | (code > 0)), rec

    init = (state, jnp.asarray(stop.peak, state.velocity.dtype), jnp.zeros((), bool))
    (state, _, _), records = jax.lax.scan(until_stop, init, None, length=n_records)
    return state, records
