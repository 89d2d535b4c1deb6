"""Run control (host side): validate, build the model, step in jitted chunks, stop, report."""

from __future__ import annotations

import dataclasses
import math
import time as _time

import jax
import jax.numpy as jnp
import numpy as np

from ._checkpoint import beside, fingerprint, load_checkpoint, save_checkpoint
from ._model import build_model, to_device
from ._params import Params
from ._records import RECORD_FIELDS, run_records
from ._state import BAD_NAMES, initial_state
from ._timestep import jacobi_lambda_max, stability_limit

__all__ = ["Result", "simulate", "prepare", "prepare_host", "RunTracker"]


@dataclasses.dataclass
class Result:
    """One run. Units: d, m, tau (forces in k* d^2). ``T`` is the number of records.

    Attributes:
        time, top_displacement: ``[T]`` at the end of each record interval.
        wall_normal_force, wall_tangential_force: ``[T, n_walls]`` mean force of each wall
            on the grain over the interval (normal: compressive positive; tangential: magnitude).
        wall_names: the walls, in the order of the force columns.
        broken_count: ``[T, 3]`` broken bonds by mode (tension, shear t, shear s).
        kinetic_energy, elastic_energy, dissipated_energy, work: ``[T]`` (dissipated: bond
            damping + contacts + energy released by breaks; work: by the walls).
        solver_iterations: ``[T]`` mean Jacobi iterations per step; solver_residual: ``[T]``
            largest final relative impulse change; max_penetration: ``[T]`` largest predicted
            overlap at a step's end.
        fmax, delta_crit: peak of the loading wall's force and the top displacement there.
        bond_break_step, bond_break_mode: ``[n_bonds]`` (-1 while intact).
        displacement: ``[n_cells, 3]``; rotation: ``[n_cells, 3]`` rotation vectors, at the end.
        status: "max displacement", "force drop", "max steps", "interrupted" or "diverged: ...".
        steps, dt, dt_limit, record_every, wall_time (s, without compile), compile_time (s).
        scene: the scene run (wall gaps in d); zeta0: the unshifted run's delta_crit when the
            requested scene had gaps in units of zeta0 (nan otherwise).
    """

    time: np.ndarray
    top_displacement: np.ndarray
    wall_normal_force: np.ndarray
    wall_tangential_force: np.ndarray
    wall_names: tuple
    broken_count: np.ndarray
    kinetic_energy: np.ndarray
    elastic_energy: np.ndarray
    dissipated_energy: np.ndarray
    work: np.ndarray
    solver_iterations: np.ndarray
    solver_residual: np.ndarray
    max_penetration: np.ndarray
    fmax: float
    delta_crit: float
    bond_break_step: np.ndarray
    bond_break_mode: np.ndarray
    displacement: np.ndarray
    rotation: np.ndarray
    status: str
    steps: int
    dt: float
    dt_limit: float
    record_every: int
    wall_time: float
    compile_time: float
    scene: object = None
    params: object = None
    state: object = None
    zeta0: float = math.nan


def rotation_vector(quat: np.ndarray) -> np.ndarray:
    """``[n, 3]`` axis * angle of unit quaternions ``[n, 4]``."""
    w, e = quat[:, 0], quat[:, 1:]
    s = np.linalg.norm(e, axis=1)
    angle = 2 * np.arctan2(s, w)
    scale = np.where(s > 0, angle / np.where(s > 0, s, 1.0), 2.0)
    return e * scale[:, None]


def prepare(tessellation, scene, params=None, *, dt=None, dt_safety: float = 0.9, force_dt: bool = False):
    """Validate and build everything a run needs: ``(model, params, dt_info)``, the model on
    the device in the scene's dtype (see ``prepare_host``)."""
    host, params, info = prepare_host(tessellation, scene, params, dt=dt, dt_safety=dt_safety, force_dt=force_dt)
    return to_device(host, jnp.dtype(scene.dtype)), params, info


def prepare_host(tessellation, scene, params=None, *, dt=None, dt_safety: float = 0.9, force_dt: bool = False):
    """Validate and build the host (numpy) model with ``dt`` (default ``dt_safety`` times the
    stability limit) and the Jacobi step set: ``(model, params, dt_info)``. A ``dt`` above the
    limit is refused unless ``force_dt``.
    """
    check_dt_safety(dt_safety)
    host, params, info = host_model(tessellation, scene, params)
    dt = choose_dt(dt, dt_safety, info["dt_limit"], force_dt)
    host, info = with_time_step(host, scene, params, info, dt)
    return host, params, info


def check_dt_safety(dt_safety) -> None:
    if not (0 < dt_safety <= 1):
        raise ValueError(f"dt_safety must lie in (0, 1], got {dt_safety!r}")


def host_model(tessellation, scene, params=None):
    """Validate and build the host model, before a time step is chosen: ``(model, params,
    info)``, ``info`` with the explicit stability limit ``dt_limit``."""
    params = Params.for_case(scene.case) if params is None else params
    params.check(scene)
    host = build_model(tessellation, scene)
    implicit = scene.bond_damping == "implicit"
    info = stability_limit(host, params, scene.bond_tangential, scene.bond_forces == "energy", implicit)
    return host, params, info


def choose_dt(dt, dt_safety: float, limit: float, force_dt: bool = False) -> float:
    """``dt``, or ``dt_safety * limit`` when None; a ``dt`` above ``limit`` is refused unless
    ``force_dt``."""
    if dt is None:
        return dt_safety * limit
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    if dt > limit and not force_dt:
        raise ValueError(
            f"dt={dt:.4g} is above the explicit stability limit {limit:.4g} (by a factor "
            f"{dt / limit:.3g}); use dt <= {limit:.4g} or pass force_dt=True"
        )
    return float(dt)


def with_time_step(host, scene, params, info, dt: float):
    """``host`` (from ``host_model``) with the time step ``dt`` and the Jacobi step that
    goes with it set, and ``info`` with ``dt`` and ``jacobi_lambda_max`` added."""
    implicit = scene.bond_damping == "implicit"
    dashpots = dict(params=params, tangential=scene.bond_tangential, dt=dt) if implicit else None
    compliance = None
    if scene.contact_stiffness is not None:
        # The same per-point compliance as _contacts.contact_geometry.
        k_face = scene.contact_stiffness * float(params.k_n) * host.bond_area / host.bond_length
        compliance = scene.contact_correction * host.face_mask.sum(axis=1) / (scene.theta * dt**2 * k_face)
    lam = jacobi_lambda_max(host, scene.cell_friction, scene.wall_friction, dashpots, compliance)
    host = host.replace(dt=np.asarray(dt), jacobi_step=np.asarray(scene.solver.relaxation / lam))
    return host, {**info, "dt": float(dt), "jacobi_lambda_max": lam}


def cast_params(params, dtype):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), params)


def check_run_control(max_displacement, stop_after_peak, record_interval, records_per_chunk):
    """Raise ``ValueError`` for run-control values out of range (before any work)."""
    if not (np.isfinite(max_displacement) and max_displacement > 0):
        raise ValueError(f"max_displacement must be a finite number > 0, got {max_displacement!r}")
    if stop_after_peak is not None and not (0 < stop_after_peak < 1):
        raise ValueError(f"stop_after_peak must lie in (0, 1) or be None, got {stop_after_peak!r}")
    if not (np.isfinite(record_interval) and record_interval > 0):
        raise ValueError(f"record_interval must be a finite number > 0, got {record_interval!r}")
    if not (isinstance(records_per_chunk, int) and records_per_chunk >= 1):
        raise ValueError(f"records_per_chunk must be an integer >= 1, got {records_per_chunk!r}")


def zeta0_of(base: Result) -> float:
    """zeta0 from the run of an unshifted scene: its delta_crit, once its loading force has
    passed the peak (fallen 1 % below it); otherwise a ValueError naming what ended the run."""
    force = base.wall_normal_force[:, check_loading(base.scene)]
    peak = int(np.argmax(force)) if len(force) else 0
    if not (base.fmax > 0 and peak < len(force) - 1 and force[-1] < 0.99 * force[peak]):
        raise ValueError(f"zeta0: the unshifted run ended ({base.status!r}, top displacement "
                         f"{base.top_displacement[-1] if len(force) else 0:.3g} d) before its force passed a peak; "
                         "raise max_displacement or max_steps")
    return float(base.delta_crit)


def check_loading(scene) -> int:
    """The index of the scene's loading (first moving) wall; refuses a scene without one."""
    for i, wall in enumerate(scene.walls):
        if wall.moving:
            return i
    raise ValueError("simulate needs a moving wall to load the grain; the scene has none")


def steps_per_record(record_interval: float, velocity: float, dt: float) -> int:
    """Steps between records: the loading wall travels ``record_interval`` (at least 1 step)."""
    return max(1, int(round(record_interval / (velocity * dt))))


def simulate(tessellation, scene, params=None, *, dt=None, dt_safety: float = 0.9, force_dt: bool = False,
             max_displacement: float = 6e-3, stop_after_peak: float | None = 0.3,
             record_interval: float = 2e-5, records_per_chunk: int = 20, max_steps: int | None = None,
             progress: bool = True, checkpoint=None, checkpoint_every: int = 10) -> Result:
    """Run one loading test of ``tessellation`` under ``scene`` until a stop criterion.

    Ctrl-C (``KeyboardInterrupt``) between or during chunks ends the run cleanly: the result
    of the chunks done, with status "interrupted" (and a checkpoint, if enabled). A scene with
    wall gaps in units of zeta0 first runs ``scene.unshifted()`` (same arguments; with a
    checkpoint ``run.h5``, its own ``run.unshifted.h5`` beside it); its delta_crit is
    ``result.zeta0``.

    Args:
        params: physical parameters (default: ``Params.for_case(scene.case)``).
        dt: time step (default ``dt_safety`` x the stability limit; above the limit refused
            unless ``force_dt``).
        max_displacement: stop once the loading wall has travelled this far (units of d).
        stop_after_peak: stop once bonds have broken and the loading force has fallen below
            this fraction of its peak (None: never).
        record_interval: wall travel between records (units of d).
        records_per_chunk: records per jitted chunk (the host checks progress between chunks).
        max_steps: optional cap on the number of steps.
        progress: show a progress bar.
        checkpoint: a file path: the state and records are saved there every
            ``checkpoint_every`` chunks, on Ctrl-C and at the end, and a run whose checkpoint
            exists resumes from it (to the result of an uninterrupted run; a finished run's
            checkpoint gives its result back without stepping). The file is left in place.
    """
    check_run_control(max_displacement, stop_after_peak, record_interval, records_per_chunk)
    if not (isinstance(checkpoint_every, int) and checkpoint_every >= 1):
        raise ValueError(f"checkpoint_every must be an integer >= 1, got {checkpoint_every!r}")
    loading = check_loading(scene)
    if scene.gaps_in_zeta0:
        control = dict(dt=dt, dt_safety=dt_safety, force_dt=force_dt, max_displacement=max_displacement,
                       stop_after_peak=stop_after_peak, record_interval=record_interval,
                       records_per_chunk=records_per_chunk, max_steps=max_steps, progress=progress)
        # The first run is checkpointed too: in a long study it is half the work.
        first = None if checkpoint is None else beside(checkpoint, "unshifted")
        zeta0 = zeta0_of(simulate(tessellation, scene.unshifted(), params, **control, checkpoint=first,
                                  checkpoint_every=checkpoint_every))
        result = simulate(tessellation, scene.with_zeta0(zeta0), params, **control, checkpoint=checkpoint,
                          checkpoint_every=checkpoint_every)
        return dataclasses.replace(result, zeta0=zeta0)
    model, params, info = prepare(tessellation, scene, params, dt=dt, dt_safety=dt_safety, force_dt=force_dt)
    dev_params = cast_params(params, jnp.dtype(scene.dtype))
    record_every = steps_per_record(record_interval, float(params.velocity), info["dt"])
    state = initial_state(model, scene)

    t0 = _time.perf_counter()
    chunk = run_records.lower(scene, model, dev_params, state, records_per_chunk, record_every).compile()
    compile_time = _time.perf_counter() - t0

    run = RunTracker(loading, max_displacement, stop_after_peak, max_steps)
    key = None
    if checkpoint is not None:
        key = fingerprint(tessellation, scene, params, info["dt"], record_every, records_per_chunk)
        saved = load_checkpoint(checkpoint, key, state)
        if saved is not None:
            state, records = saved
            run.update(records, int(state.step), int(state.bad_step), int(state.bad_quantity))
    bar = _progress(progress, max_displacement)
    t0 = _time.perf_counter()
    try:
        while run.status is None:
            new_state, rec = chunk(model, dev_params, state)
            rec = jax.device_get(rec)
            state = new_state
            run.update(rec, int(state.step), int(state.bad_step), int(state.bad_quantity))
            if key is not None and (run.status is not None or len(run.chunks) % checkpoint_every == 0):
                save_checkpoint(checkpoint, key, jax.device_get(state), run.chunks)
            if bar is not None:
                bar.update(min(run.top, max_displacement) - bar.n)
    except KeyboardInterrupt:
        if not run.chunks:
            raise
        run.status = "interrupted"
        if key is not None and run.chunks:
            save_checkpoint(checkpoint, key, jax.device_get(state), run.chunks)
    wall_time = _time.perf_counter() - t0
    if bar is not None:
        bar.close()
    return run.result(tessellation, scene, params, jax.device_get(state), info, record_every,
                      wall_time, compile_time)


class RunTracker:
    """Host-side bookkeeping of one run between chunks: its records and its stop criterion.

    ``status`` stays None while the run goes on; ``update`` sets it to "force drop",
    "max displacement", "max steps" or "diverged: ..." once a criterion is met.
    """

    def __init__(self, loading: int, max_displacement: float, stop_after_peak, max_steps):
        self.loading = loading
        self.max_displacement = max_displacement
        self.stop_after_peak = stop_after_peak
        self.max_steps = max_steps
        self.chunks: list[dict] = []
        self.status: str | None = None
        self.stop: int | None = None
        self.top = 0.0

    def update(self, rec: dict, steps: int, bad_step: int, bad_quantity: int) -> None:
        """Take one chunk's records (host arrays) and the state's step counters."""
        self.chunks.append(rec)
        self.top = float(rec["top_displacement"][-1])
        if bad_step >= 0:
            self.status = f"diverged: {BAD_NAMES[bad_quantity]} not finite at step {bad_step}"
            return
        force = np.concatenate([c["wall_normal_force"][:, self.loading] for c in self.chunks])
        broken = np.concatenate([c["broken_count"].sum(axis=1) for c in self.chunks])
        self.stop = _stop_index(force, broken, self.stop_after_peak)
        if self.stop is not None:
            self.status = "force drop"
        elif self.top >= self.max_displacement:
            self.status = "max displacement"
        elif self.max_steps is not None and steps >= self.max_steps:
            self.status = "max steps"

    def result(self, tessellation, scene, params, final, info, record_every, wall_time, compile_time) -> Result:
        """The ``Result`` from the records and the final (host) state ``final``, which may be
        padded beyond the tessellation's cells and bonds."""
        records = {k: np.concatenate([c[k] for c in self.chunks]) for k in RECORD_FIELDS}
        if self.status == "force drop":
            records = {k: v[:self.stop + 1] for k, v in records.items()}
        elif self.status == "max displacement":
            keep = int(np.searchsorted(records["top_displacement"], self.max_displacement * (1 - 1e-9))) + 1
            records = {k: v[:keep] for k, v in records.items()}
        force = records["wall_normal_force"][:, self.loading]
        peak = int(np.nanargmax(force)) if np.any(np.isfinite(force)) else 0
        n_cells, n_bonds = tessellation.n_cells, tessellation.n_faces
        return Result(
            **records,
            wall_names=scene.wall_names,
            fmax=float(force[peak]),
            delta_crit=float(records["top_displacement"][peak]),
            bond_break_step=np.asarray(final.bond_break_step)[:n_bonds],
            bond_break_mode=np.asarray(final.bond_break_mode)[:n_bonds],
            displacement=np.asarray(final.displacement, dtype=float)[:n_cells],
            rotation=rotation_vector(np.asarray(final.rotation, dtype=float)[:n_cells]),
            status=self.status,
            steps=int(final.step),
            dt=info["dt"],
            dt_limit=info["dt_limit"],
            record_every=record_every,
            wall_time=wall_time,
            compile_time=compile_time,
            scene=scene,
            params=params,
            state=final,
        )


def _stop_index(force, broken, fraction):
    """The first record where bonds have broken and the force is below ``fraction`` of the
    peak so far, after that peak (None if there is none)."""
    if fraction is None or len(force) == 0:
        return None
    peak_so_far = np.maximum.accumulate(force)
    hit = np.flatnonzero((broken > 0) & (force < fraction * peak_so_far) & (peak_so_far > 0))
    return int(hit[0]) if len(hit) else None


def _progress(enabled, total):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="d", unit_scale=False, desc="top wall travel",
                bar_format="{l_bar}{bar}| {n:.2e}/{total:.2e} d [{elapsed}<{remaining}]")
