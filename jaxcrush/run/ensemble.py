"""Ensembles: many (tessellation, scene, params) members in batches, vmapped over the members
and sharded over the devices.

Members are grouped by what their compiled step needs to share: the scene's model terms,
solver and dtype (wall positions live in the model arrays, so scenes that differ only in
their walls' normals or gaps, e.g. several contact angles, batch together) and the number
of walls, and split into size classes (cell counts within a factor ``SIZE_RATIO`` = 1.5 of
the class's smallest). Each such group compiles one program: its members are padded to common capacities
(``model.build.pad_model``: padded cells have no interaction, padded bonds start broken, padded
contact points carry no impulse) and run, in batches of one length, with one time step, the
smallest of its members' (``dt_safety`` x each member's stability limit), and one record
interval in steps. A member's ``wall_time`` is the time from its batch's start to its own
stop (compile apart). A member's ``Result`` equals
``simulate(member.tessellation, member.scene, member.params, dt=result.dt)`` (``benchmarks``
and ``tests/test_ensemble.py`` measure how closely). Members whose walls are shifted in units
of zeta0 run after an ensemble of their unshifted scenes, which gives each its zeta0.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pathlib
import time as _time
from collections.abc import Callable, Collection, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .._params import Params, stack_params
from .._result import Result, RunControl
from .._scene import Scene, Wall
from ..dynamics.scan import run_records
from ..dynamics.state import initial_state
from ..model.build import capacities, pad_model, to_device
from ..model.prepare import (DT_SAFETY, cast_params, check_dt, check_dt_safety, check_inputs, check_loading,
                             choose_dt, host_model, steps_per_record, with_time_step)
from .checkpoint import (BATCH_CHECKPOINT_SECONDS, batch_fingerprint, fingerprint, load_batch_checkpoint,
                         save_batch_checkpoint)
from .pool import WorkerPool
from .simulate import RunTracker, zeta0_of

__all__ = ["Member", "simulate_ensemble", "batch_key"]


@dataclasses.dataclass(frozen=True)
class Member:
    """One member of an ensemble.

    Attributes:
        tessellation: the grain.
        scene: the loading (walls, model terms).
        params: physical parameters (None: ``Params.for_case(scene.case)``).
        label: free-form description (seed, alpha, ...) carried into the store.
    """

    tessellation: object
    scene: Scene
    params: Params | None = None
    label: dict = dataclasses.field(default_factory=dict)


SIZE_RATIO = 1.5  # members whose cell counts differ by more run in separate programs


def batch_key(scene: Scene) -> Scene:
    """The scene as the compiled step sees it: walls reduced to their number (their geometry
    is in the model), so that members that differ only in wall geometry share a program."""
    return scene.replace(walls=tuple(Wall(f"wall{i}", (0.0, 0.0, 1.0)) for i in range(len(scene.walls))))


def simulate_ensemble(members: Sequence[Member], *, batch_size: int | None = None,
                      devices: Sequence[jax.Device] | None = None, dt: float | None = None,
                      dt_safety: float = DT_SAFETY, max_displacement: float = RunControl.max_displacement,
                      stop_after_peak: float | None = RunControl.stop_after_peak,
                      record_interval: float = RunControl.record_interval,
                      records_per_chunk: int = RunControl.records_per_chunk, max_steps: int | None = None,
                      on_result: Callable[[int, Result], None] | None = None,
                      progress: bool = True, processes: int = 1, skip: Collection[int] = (),
                      checkpoint_dir: str | os.PathLike | None = None) -> list[Result | None]:
    """Run every member (the run control of ``simulate``) and return their results in order.

    Args:
        members: the members; all are validated before any runs.
        batch_size: members vmapped together (default: one per device); rounded up to a
            multiple of the number of devices, whose member axis is sharded over them.
        devices: the devices to shard over (default ``jax.devices()``: after
            ``jax.distributed.initialize()``, those of every process; each process then
            builds every member and runs its shards, and all of them return every result).
        dt: one time step for every member (default: per group of members sharing a program,
            ``dt_safety`` x the smallest stability limit of its members).
        on_result: called as ``on_result(index, result)`` as soon as each member finishes
            (for example to store it), in finishing order; on every process of a
            multi-process run (``jax.process_index()`` tells them apart).
        processes: on a CPU, run the batches in this many worker processes, each pinned to
            its own core (``run.pool``; the fastest layout on a multi-core CPU, see
            benchmarks/RESULTS.md) and each on one device, instead of in this process on
            ``devices``; results are the same. The workers take the longest batches first
            (members x contact points x iterations per step x steps per unit of
            displacement), so that the ensemble does not end on one. Call it from a script only under
            ``if __name__ == "__main__":`` (the workers are spawned).
        skip: indices of members not to run (their results are None): they still count in
            their groups, so that the others run with the time step, capacities and batches
            they would have had with them (to finish an interrupted ensemble as it would have
            run; a skipped member shifted in units of zeta0 still has its zeta0 measured).
        checkpoint_dir: a folder for the batches' checkpoints (``run.checkpoint``): each
            running batch saves its state and records there about once a minute
            (``BATCH_CHECKPOINT_SECONDS``), in a file named by its fingerprint, and a batch
            whose file is there resumes from it (its members then end as if never stopped, and
            their ``wall_time`` counts the time before the stop); a batch's file is removed once
            ``on_result`` has returned for all of its members. None: no checkpoints.
        The other arguments are those of ``simulate``.
    """
    control = RunControl(max_displacement, stop_after_peak, record_interval, records_per_chunk, max_steps)
    check_dt_safety(dt_safety)
    check_dt(dt)
    _check_processes(processes, devices)
    if not (checkpoint_dir is None or isinstance(checkpoint_dir, (str, os.PathLike))):
        raise ValueError(f"checkpoint_dir must be None or a folder path, got {checkpoint_dir!r}")
    if checkpoint_dir is not None and pathlib.Path(checkpoint_dir).exists() and not pathlib.Path(checkpoint_dir).is_dir():
        raise ValueError(f"checkpoint_dir must be a folder (or not exist yet), got the file {str(checkpoint_dir)!r}")
    if checkpoint_dir is not None and jax.process_count() > 1:
        raise ValueError(f"checkpoint_dir must be None in a jax.distributed run ({jax.process_count()} processes "
                         f"would share its files), got {checkpoint_dir!r}")
    skip = frozenset(skip)
    bad = [i for i in skip if not (isinstance(i, (int, np.integer)) and 0 <= i < len(members))]
    if bad:
        raise ValueError(f"skip must hold member indices in [0, {len(members)}), got {sorted(bad)}")
    checkpoint_dir = None if checkpoint_dir is None else pathlib.Path(checkpoint_dir)
    options = dict(batch_size=batch_size, devices=devices, dt=dt, dt_safety=dt_safety, control=control,
                   on_result=on_result, progress=progress, built={}, skip=skip, checkpoint_dir=checkpoint_dir)
    if processes == 1:
        return _simulate_ensemble(members, None, **options)
    # Started first: the workers import JAX while this process prepares the members.
    with WorkerPool(processes) as pool:
        return _simulate_ensemble(members, pool, **options)


def _simulate_ensemble(members, pool: WorkerPool | None, *, batch_size, devices, dt, dt_safety, control,
                       on_result, progress, built, checkpoint_dir, skip=frozenset()):
    """``simulate_ensemble``, its batches run here on ``devices`` or, with a ``pool``, by its
    workers, each on its own device. ``built`` holds the host models made so far (``_host``),
    shared with the zeta0 runs."""
    devices = list(jax.devices() if devices is None else devices) if pool is None else jax.devices()[:1]
    if batch_size is None:
        batch_size = len(devices)
    if not (isinstance(batch_size, int) and batch_size >= 1):
        raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    batch_size = -(-batch_size // len(devices)) * len(devices)
    members = list(members)
    prepared = []  # per member: (host model without its time step, info)
    for i, m in enumerate(members):
        if not isinstance(m, Member):
            raise ValueError(f"ensemble member {i} must be a jc.Member, got {type(m).__name__}")
        try:
            check_inputs(m.tessellation, m.scene, m.params)
            check_loading(m.scene)
            host, params, info = _host(built, m.tessellation, m.scene.unshifted(), m.params)
            choose_dt(dt, dt_safety, info)
        except ValueError as err:
            raise ValueError(f"ensemble member {i} ({m.label or 'no label'}): {err}") from None
        members[i] = dataclasses.replace(m, params=params)
        prepared.append((host, info))
    zeta0 = _zeta0s(members, pool, dict(batch_size=batch_size, devices=None if pool else devices, dt=dt,
                                        dt_safety=dt_safety, control=control, progress=progress, on_result=None,
                                        built=built, checkpoint_dir=checkpoint_dir))
    for i in np.flatnonzero(np.isfinite(zeta0)):
        # The shifted scene may have other wall candidates than the unshifted one: rebuild.
        members[i] = dataclasses.replace(members[i], scene=members[i].scene.with_zeta0(float(zeta0[i])))
        host, _, info = _host(built, members[i].tessellation, members[i].scene, members[i].params)
        choose_dt(dt, dt_safety, info)
        prepared[i] = (host, info)
    limits = [info["dt_limit"] for _, info in prepared]
    caps = [capacities(host) for host, _ in prepared]

    batches = []
    for scene, index in _groups(members):
        # One program per group: common capacities, time step and batch length.
        group_caps = {k: max(caps[i][k] for i in index) for k in caps[index[0]]}
        group_dt = dt if dt is not None else dt_safety * min(limits[i] for i in index)
        length = min(batch_size, -(-len(index) // len(devices)) * len(devices))
        velocity = max(float(np.max(members[i].params.velocity)) for i in index)
        record_every = steps_per_record(control.record_interval, velocity, group_dt)
        for start in range(0, len(index), length):
            run = [i for i in index[start:start + length] if i not in skip]
            if run:
                path = None
                if checkpoint_dir is not None:
                    key = batch_fingerprint([fingerprint(members[i].tessellation, members[i].scene, members[i].params,
                                                         group_dt, record_every, control.records_per_chunk)
                                             for i in run], length, group_caps)
                    path = checkpoint_dir / f"batch-{key}.h5"
                batches.append(_Batch(scene, tuple(run), [members[i] for i in run], [prepared[i] for i in run], length,
                                      group_caps, group_dt, record_every, control, path))
    results: list[Result | None] = [None] * len(members)
    bar = _progress(progress, len(members) - len(skip))
    if pool is not None:
        # The workers take batches in this order: the longest first, so that the ensemble does
        # not end on one long batch while the other workers idle.
        batches.sort(key=_batch_cost, reverse=True)
        finished = ((batches[n], item) for n, item in pool.imap(_run_batch, batches))
    else:
        cache = {"devices": devices}
        finished = ((batch, item) for batch in batches for item in _run_batch(batch, cache))
    if checkpoint_dir is not None:
        checkpoint_dir.mkdir(parents=True, exist_ok=True)
    with contextlib.closing(finished):
        for batch, (j, result) in finished:
            i = batch.index[j]
            results[i] = dataclasses.replace(result, zeta0=float(zeta0[i]))
            if on_result is not None:
                on_result(i, results[i])
            if batch.checkpoint is not None and all(results[k] is not None for k in batch.index):
                batch.checkpoint.unlink(missing_ok=True)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return results


def _batch_cost(batch: "_Batch") -> float:
    """A batch's cost up to a common factor: its members times their contact points (face rows
    x points per face + wall points) times solver iterations per step times steps per unit of
    top displacement."""
    caps = batch.caps
    points = caps["n_bonds"] * caps["points_per_face"] + caps["n_wall_points"]
    velocity = max(float(np.max(m.params.velocity)) for m in batch.members)
    return batch.length * points * batch.scene.solver.max_iter / (batch.dt * velocity)


def _check_processes(processes, devices) -> None:
    if not (isinstance(processes, int) and processes >= 1):
        raise ValueError(f"processes must be an integer >= 1, got {processes!r}")
    if processes == 1:
        return
    if devices is not None:
        raise ValueError("devices and processes > 1 exclude each other: each worker process runs on its own "
                         "device")
    if jax.process_count() > 1:
        raise ValueError(f"processes must be 1 in a jax.distributed run ({jax.process_count()} processes "
                         f"already share the work), got {processes}")
    if jax.default_backend() != "cpu":
        raise ValueError(f"processes > 1 runs members on CPU cores; on {jax.default_backend()} use "
                         f"processes=1 (the devices), got processes={processes}")


def _groups(members: list[Member], size_ratio: float = SIZE_RATIO) -> list[tuple[Scene, list[int]]]:
    """``(batch_key, member indices)`` per program: members of one batch key, split into size
    classes (sorted by cell count, a new class where the count exceeds ``size_ratio`` times the
    class's smallest) so that a small grain is not padded to a large one's capacities and run
    at its smaller time step."""
    keyed: dict = {}
    for i, m in enumerate(members):
        keyed.setdefault(batch_key(m.scene), []).append(i)
    out = []
    for key, index in keyed.items():
        index = sorted(index, key=lambda i: members[i].tessellation.n_cells)
        start = 0
        for k in range(1, len(index) + 1):
            if k == len(index) or (members[index[k]].tessellation.n_cells
                                   > size_ratio * members[index[start]].tessellation.n_cells):
                out.append((key, index[start:k]))
                start = k
    return out


def _host(built: dict, tessellation, scene, params):
    """``host_model(tessellation, scene, params)``, built once per ensemble for each
    (tessellation, scene, params) and kept in ``built``."""
    params = Params.for_case(scene.case) if params is None else params
    key = (id(tessellation), scene, _params_key(params))
    if key not in built:
        built[key] = host_model(tessellation, scene, params)
    return built[key]


def _params_key(params: Params) -> tuple:
    return tuple(np.asarray(getattr(params, f.name)).tobytes() for f in dataclasses.fields(params))


def _zeta0s(members: list[Member], pool: WorkerPool | None, options: dict) -> np.ndarray:
    """``[len(members)]`` zeta0 of each member whose scene has wall gaps in units of zeta0 (nan
    for the others): the delta_crit of its unshifted scene, run as an ensemble first, once for
    members that share the tessellation, unshifted scene and params."""
    out = np.full(len(members), np.nan)
    bases: dict = {}
    for i, m in enumerate(members):
        if m.scene.gaps_in_zeta0:
            key = (id(m.tessellation), m.scene.unshifted(), _params_key(m.params))
            bases.setdefault(key, []).append(i)
    if not bases:
        return out
    runs = [Member(members[index[0]].tessellation, key[1], members[index[0]].params,
                   {**members[index[0]].label, "zeta0_of": "unshifted"}) for key, index in bases.items()]
    for index, base in zip(bases.values(), _simulate_ensemble(runs, pool, **options)):
        try:
            out[index] = zeta0_of(base)
        except ValueError as err:
            raise ValueError(f"ensemble member {index[0]} ({members[index[0]].label or 'no label'}): {err}") from None
    return out


@dataclasses.dataclass(frozen=True)
class _Batch:
    """One batch of a group: ``members`` (the ensemble's ``index``; ``prepared``: each one's
    host model before its time step and its info) padded to ``caps``, run ``length`` wide at
    time step ``dt`` by the group's program; ``checkpoint``: its checkpoint file (or None)."""

    scene: Scene
    index: tuple
    members: list
    prepared: list
    length: int
    caps: dict
    dt: float
    record_every: int
    control: RunControl
    checkpoint: pathlib.Path | None = None


class _Program:
    """The vmapped, sharded chunk of one group, compiled at its first batch."""

    def __init__(self, scene, devices, records_per_chunk, record_every):
        self.scene = scene
        self.record_every = record_every
        self.sharding = NamedSharding(Mesh(np.array(devices), ("member",)), PartitionSpec("member"))
        self.chunk = jax.jit(jax.vmap(lambda m, p, s, r: run_records(scene, m, p, s, records_per_chunk, record_every,
                                                                     stop=r)),
                             in_shardings=self.sharding, out_shardings=self.sharding)
        self.compiled = None
        self.compile_time = 0.0

    def __call__(self, model, params, state, rule):
        if self.compiled is None:
            t0 = _time.perf_counter()
            self.compiled = self.chunk.lower(model, params, state, rule).compile()
            self.compile_time = _time.perf_counter() - t0
        return self.compiled(model, params, state, rule)


def _run_batch(batch: _Batch, cache: dict):
    """Yield ``(position in batch, Result)`` as the members of one batch finish; ``cache``
    holds the compiled programs (and ``"devices"``, default this process's first device)."""
    # What fixes the compiled program (a worker's cache outlives one ensemble: the zeta0 runs).
    chunk_records = batch.control.records_per_chunk
    key = (batch.scene, chunk_records, batch.record_every, batch.length, tuple(sorted(batch.caps.items())))
    if key not in cache:
        cache[key] = _Program(batch.scene, cache.get("devices", jax.devices()[:1]), chunk_records,
                              batch.record_every)
    program, scene, members, caps, length = cache[key], batch.scene, batch.members, batch.caps, batch.length
    hosts, infos = [], []
    for m, (host, info) in zip(members, batch.prepared):
        host, info = with_time_step(host, m.scene, m.params, info, batch.dt)
        hosts.append(pad_model(host, **caps))
        infos.append(info)
    # Fill the batch up to its length with copies of the last member (ignored).
    fill = length - len(members)
    params = [m.params for m in members] + [members[-1].params] * fill
    n_bonds = [m.tessellation.n_faces for m in members] + [members[-1].tessellation.n_faces] * fill
    dtype = jnp.dtype(scene.dtype)
    model = to_device(jax.tree_util.tree_map(lambda *xs: np.stack(xs), *(hosts + [hosts[-1]] * fill)), dtype)
    params = cast_params(stack_params(params, n_bonds, caps["n_bonds"]), dtype)
    state = jax.vmap(lambda m: initial_state(m, scene))(model)
    # Every array (records included) has the member axis first: shard it over the devices.
    model, params, state = _to_global((model, params, state), program.sharding)

    trackers = [RunTracker(check_loading(m.scene), batch.control, info) for m, info in zip(members, infos)]
    finals: dict = {}  # position -> final host state of the members finished
    spent = 0.0  # wall time before a resumed checkpoint
    if batch.checkpoint is not None:
        final_template = jax.tree_util.tree_map(lambda a: a[0], _fetch(state))
        saved = load_batch_checkpoint(batch.checkpoint, batch.checkpoint.stem.removeprefix("batch-"), _fetch(state),
                                      final_template)
        if saved is not None:
            host_state, records, finals, spent = saved
            state = _to_global(host_state, program.sharding)
            bad_step, bad_quantity = _fetch((state.bad_step, state.bad_quantity))
            for j, t in enumerate(trackers):
                if j in records:
                    t.update(records[j], int(bad_step[j]), int(bad_quantity[j]))
    compiles_here = program.compiled is None
    t0 = _time.perf_counter()

    def finish(j):
        m = members[j]
        wall = spent + _time.perf_counter() - t0 - (program.compile_time if compiles_here else 0.0)
        return j, trackers[j].result(m.tessellation, m.scene, m.params, finals[j], infos[j], program.record_every,
                                     wall, program.compile_time)

    for j in sorted(finals):
        yield finish(j)
    saved_at = _time.perf_counter()
    while any(t.status is None for t in trackers):
        rules = [t.rule(scene.dtype) for t in trackers] + [trackers[-1].rule(scene.dtype)] * fill
        rule = _to_global(jax.tree_util.tree_map(lambda *xs: np.stack(xs), *rules), program.sharding)
        state, rec = program(model, params, state, rule)
        rec, bad_step, bad_quantity = _fetch((rec, state.bad_step, state.bad_quantity))
        ended = []
        for j, t in enumerate(trackers):
            if t.status is not None:
                continue
            t.update({k: v[j] for k, v in rec.items()}, int(bad_step[j]), int(bad_quantity[j]))
            if t.status is not None:
                finals[j] = jax.tree_util.tree_map(lambda a, j=j: a[j], _fetch(state))
                ended.append(j)
        if batch.checkpoint is not None and (ended or _time.perf_counter() - saved_at >= BATCH_CHECKPOINT_SECONDS):
            # Saved before the finished members are handed on: a stop after this point replays them.
            save_batch_checkpoint(batch.checkpoint, batch.checkpoint.stem.removeprefix("batch-"), _fetch(state),
                                  [t.chunks for t in trackers], finals,
                                  spent + _time.perf_counter() - t0 - (program.compile_time if compiles_here else 0.0))
            saved_at = _time.perf_counter()
        for j in ended:
            yield finish(j)


def _to_global(tree, sharding):
    """Arrays of the whole batch (the same on every process) as arrays sharded over the mesh,
    which may span several processes (``jax.distributed``)."""
    def put(a):
        a = np.asarray(a)
        return jax.make_array_from_callback(a.shape, sharding, lambda index: a[index])

    return jax.tree_util.tree_map(put, tree)


def _fetch(tree):
    """Host copies of (possibly multi-process) sharded arrays, on every process."""
    if jax.process_count() == 1:
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def _progress(enabled, total):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="member", desc="ensemble")
