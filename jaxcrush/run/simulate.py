"""One run (host loop): step jitted chunks of records, check the stop criteria between them,
checkpoint, and assemble the ``Result``; the two-pass zeta0 logic of gap-shifted scenes."""

from __future__ import annotations

import dataclasses
import os
import time as _time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .._params import Params
from .._scene import Scene
from .._result import (JITTER_WARNING, RECORD_FIELDS, ForceJitterWarning, Result, RunControl, force_jitter, peak_index,
                       rotation_vector)
from ..dynamics.scan import ENERGY_GROWTH, STOP_NAMES, StopRule, run_records
from ..dynamics.state import BAD_NAMES, initial_state
from ..grain.tessellation import Tessellation
from ..model.prepare import (DT_SAFETY, cast_params, check_dt, check_dt_safety, check_inputs, check_loading, prepare,
                             steps_per_record)
from .checkpoint import beside, fingerprint, load_checkpoint, save_checkpoint

__all__ = ["simulate", "RunTracker", "zeta0_of"]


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


def simulate(tessellation: Tessellation, scene: Scene, params: Params | None = None, *, dt: float | None = None,
             dt_safety: float = DT_SAFETY, force_dt: bool = False,
             max_displacement: float = RunControl.max_displacement,
             stop_after_peak: float | None = RunControl.stop_after_peak,
             record_interval: float = RunControl.record_interval,
             records_per_chunk: int = RunControl.records_per_chunk, max_steps: int | None = None,
             progress: bool = True, checkpoint: str | os.PathLike | None = None, checkpoint_every: int = 10) -> Result:
    """Run one loading test of ``tessellation`` under ``scene`` until a stop criterion.

    Ctrl-C (``KeyboardInterrupt``) between or during chunks ends the run cleanly: the result
    of the chunks done, with status "interrupted" (and a checkpoint, if enabled). A scene with
    wall gaps in units of zeta0 first runs ``scene.unshifted()`` (same arguments; with a
    checkpoint ``run.h5``, its own ``run.unshifted.h5`` beside it); its delta_crit is
    ``result.zeta0``.

    Args:
        params: physical parameters (default: ``Params.for_case(scene.case)``).
        dt: time step (default ``dt_safety`` x the stability limit; above the limit refused
            unless ``force_dt``, and then watched: a record whose kinetic energy exceeds
            ``dynamics.scan.ENERGY_GROWTH`` x the walls' work stops the run as "diverged").
        max_displacement, stop_after_peak, record_interval, records_per_chunk, max_steps:
            when to record and stop (``RunControl``, which holds their defaults).
        progress: show a progress bar.
        checkpoint: a file path: the state and records are saved there every
            ``checkpoint_every`` chunks, on Ctrl-C and at the end, and a run whose checkpoint
            exists resumes from it (to the result of an uninterrupted run; a finished run's
            checkpoint gives its result back without stepping). The file is left in place.
    """
    control = RunControl(max_displacement, stop_after_peak, record_interval, records_per_chunk, max_steps)
    if not (isinstance(checkpoint_every, int) and checkpoint_every >= 1):
        raise ValueError(f"checkpoint_every must be an integer >= 1, got {checkpoint_every!r}")
    check_inputs(tessellation, scene, params)
    check_dt(dt)
    check_dt_safety(dt_safety)
    loading = check_loading(scene)
    if scene.gaps_in_zeta0:
        same = dict(dt=dt, dt_safety=dt_safety, force_dt=force_dt, progress=progress,
                    **dataclasses.asdict(control))
        # The first run is checkpointed too: in a long study it is half the work.
        first = None if checkpoint is None else beside(checkpoint, "unshifted")
        zeta0 = zeta0_of(simulate(tessellation, scene.unshifted(), params, **same, checkpoint=first,
                                  checkpoint_every=checkpoint_every))
        result = simulate(tessellation, scene.with_zeta0(zeta0), params, **same, checkpoint=checkpoint,
                          checkpoint_every=checkpoint_every)
        return dataclasses.replace(result, zeta0=zeta0)
    model, params, info = prepare(tessellation, scene, params, dt=dt, dt_safety=dt_safety, force_dt=force_dt)
    dev_params = cast_params(params, jnp.dtype(scene.dtype))
    record_every = steps_per_record(record_interval, float(params.velocity), info["dt"])
    state = initial_state(model, scene)

    t0 = _time.perf_counter()
    run = RunTracker(loading, control, info)
    chunk = run_records.lower(scene, model, dev_params, state, records_per_chunk, record_every, False,
                              run.rule(scene.dtype)).compile()
    compile_time = _time.perf_counter() - t0

    key = None
    if checkpoint is not None:
        key = fingerprint(tessellation, scene, params, info["dt"], record_every, records_per_chunk)
        saved = load_checkpoint(checkpoint, key, state)
        if saved is not None:
            state, records = saved
            run.update(records, int(state.bad_step), int(state.bad_quantity))
    bar = _progress(progress, max_displacement)
    t0 = _time.perf_counter()
    try:
        while run.status is None:
            new_state, rec = chunk(model, dev_params, state, run.rule(scene.dtype))
            rec = jax.device_get(rec)
            state = new_state
            run.update(rec, int(state.bad_step), int(state.bad_quantity))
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
    """Host-side bookkeeping of one run between chunks: its records, its stop rule and status.

    The criteria are checked on the device (``dynamics.scan.StopRule``): each chunk's records
    carry a ``stop`` code, and ``update`` keeps the records up to the first record that stops
    the run, whose state the chunk returns. ``status`` stays None while the run goes on, then
    is "force drop", "max displacement", "max steps" or "diverged: ...".
    """

    def __init__(self, loading: int, control: RunControl, info: dict | None = None):
        """``info``: the run's ``dt`` and ``dt_limit``; a time step above the limit switches
        the energy watch on (``dynamics.scan.ENERGY_GROWTH``)."""
        self.loading = loading
        self.control = control
        self.dt = None if info is None else info["dt"]
        self.watch_energy = info is not None and info["dt"] > info["dt_limit"]
        self.chunks: list[dict] = []
        self.status: str | None = None
        self.top = 0.0
        self.peak = -np.inf

    def rule(self, dtype) -> StopRule:
        """The stop rule of the next chunk (numpy scalars, floats in the scene's ``dtype``),
        with the loading force's running maximum so far."""
        c, real = self.control, np.dtype(dtype).type
        return StopRule(loading=np.int32(self.loading),
                        fraction=real(0.0 if c.stop_after_peak is None else c.stop_after_peak),
                        max_displacement=real(c.max_displacement),
                        max_steps=np.int32(np.iinfo(np.int32).max if c.max_steps is None else c.max_steps),
                        peak=real(self.peak), energy_growth=real(ENERGY_GROWTH if self.watch_energy else 0.0))

    def update(self, rec: dict, bad_step: int, bad_quantity: int) -> None:
        """Take one chunk's records (host arrays) and the state's divergence counters."""
        codes = rec.get("stop")  # None: a checkpoint written before the rule
        hit = np.flatnonzero(codes > 0) if codes is not None else []
        if len(hit):
            rec = {k: v[:hit[0] + 1] for k, v in rec.items()}
        self.chunks.append(rec)
        if len(rec["top_displacement"]):
            self.top = float(rec["top_displacement"][-1])
            self.peak = max(self.peak, float(np.max(rec["wall_normal_force"][:, self.loading])))
        if len(hit):
            code = int(codes[hit[0]])
            if code == 4:
                self.status = f"diverged: {BAD_NAMES[bad_quantity]} not finite at step {bad_step}"
            elif code == 5:
                self.status = (f"diverged: kinetic energy {rec['kinetic_energy'][-1]:.3g} above {ENERGY_GROWTH:g} x "
                               f"the walls' work {rec['work'][-1]:.3g} by step {round(rec['time'][-1] / self.dt)} "
                               "(the time step is above its limit, dt_limit)")
            else:
                self.status = STOP_NAMES[code]

    def result(self, tessellation, scene, params, final, info, record_every, wall_time, compile_time) -> Result:
        """The ``Result`` from the records and the final (host) state ``final`` (the state of
        the last record kept), which may be padded beyond the tessellation's cells and bonds."""
        records = {k: np.concatenate([c[k] for c in self.chunks]) for k in RECORD_FIELDS}
        force = records["wall_normal_force"][:, self.loading]
        peak = peak_index(force)
        jitter = force_jitter(records["top_displacement"], force, peak)
        # A diverged run's force is the blow-up's, and its status says so.
        if jitter > JITTER_WARNING and not (self.status or "").startswith("diverged"):
            damp = (", damp it with Scene(contact_correction=0.05) (benchmarks/RESULTS.md, \"The loading "
                    "force's jitter\")," if scene.contact_law == "gap" and scene.contact_correction > 0.05 else "")
            warnings.warn(f"the loading force jitters by {jitter:.1%} of Fmax from record to record before its peak "
                          f"(above {JITTER_WARNING:.0%}): the contact solve has not converged there, and Fmax, the "
                          "largest record, sits above the force by about as much; raise Solver(max_iter=...)" + damp
                          + " or take Result.peak(window=3)", ForceJitterWarning, stacklevel=2)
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


def _progress(enabled, total):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="d", unit_scale=False, desc="top wall travel",
                bar_format="{l_bar}{bar}| {n:.2e}/{total:.2e} d [{elapsed}<{remaining}]")
