"""Checkpoints of a long run (its state and records every K chunks) and of an ensemble's
batch (its members' stacked state, each one's records, the final states of those already
finished and the wall time spent); HDF5, written atomically.

A run resumed from a checkpoint continues with the same compiled chunk from the same state
(stored exactly, in its own dtype), so it ends with the same result as an uninterrupted run.
A checkpoint records a fingerprint of the run (seeds, scene, params, dt, record and chunk
sizes; for a batch, its members' and its padding) and is refused for any other run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import pathlib
import shutil

import jax.numpy as jnp
import numpy as np

from ..io.serialise import atomic_write, params_to_dict, scene_to_dict

__all__ = ["fingerprint", "batch_fingerprint", "save_checkpoint", "load_checkpoint", "save_batch_checkpoint",
           "load_batch_checkpoint", "beside", "remove_checkpoints", "BATCH_CHECKPOINT_SECONDS"]

_FORMAT = "jaxcrush-checkpoint"
_BATCH_FORMAT = "jaxcrush-batch-checkpoint"

# An ensemble batch saves its checkpoint after the first chunk that ends this long after the
# last save: at most about a minute of a batch is lost, and small fast batches do not spend
# their time writing files.
BATCH_CHECKPOINT_SECONDS = 60.0


def fingerprint(tessellation, scene, params, dt: float, record_every: int, records_per_chunk: int) -> str:
    """A digest of everything that determines a run's chunks."""
    payload = json.dumps(dict(scene=scene_to_dict(scene), params=params_to_dict(params), dt=float(dt).hex(),
                              record_every=record_every, records_per_chunk=records_per_chunk), sort_keys=True)
    digest = hashlib.sha256(payload.encode())
    digest.update(np.ascontiguousarray(tessellation.seeds, float).tobytes())
    return digest.hexdigest()


def batch_fingerprint(members: list[str], length: int, caps: dict) -> str:
    """A digest of a batch: its members' ``fingerprint`` in order, its length (members are
    padded to it) and its capacities."""
    payload = json.dumps(dict(members=members, length=length, caps={k: int(v) for k, v in caps.items()}),
                         sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


def beside(path, name: str) -> pathlib.Path:
    """The path of a related run's checkpoint next to ``path``: ``run.h5`` -> ``run.<name>.h5``."""
    path = pathlib.Path(path)
    return path.with_name(f"{path.stem}.{name}{path.suffix}")


def remove_checkpoints(folder) -> None:
    """Remove the checkpoint folder of a finished sweep or study with what it still holds (None
    or a missing folder: nothing). A batch removes its own file once its members are handed on,
    but a member handed on and stored just before an interruption leaves its batch's file
    behind, which the resumed run (a batch without that member: another fingerprint) never
    reads."""
    if folder is not None and pathlib.Path(folder).is_dir():
        shutil.rmtree(folder)


def save_checkpoint(path, key: str, state, chunks: list[dict]) -> None:
    """Write the host ``state`` and the records so far (``chunks``) to ``path``, atomically."""
    import h5py

    def write(tmp):
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = _FORMAT
            f.attrs["fingerprint"] = key
            _write_state(f.create_group("state"), state)
            _write_records(f.create_group("records"), chunks)

    atomic_write(path, write)


def load_checkpoint(path, key: str, state_template):
    """``(state, records)`` from ``path`` or None if there is no file; ``ValueError`` for a
    checkpoint of another run or an unreadable file."""
    with _opened(path, key, _FORMAT) as f:
        if f is None:
            return None
        return _read_state(f["state"], state_template), _read_records(f["records"])


def save_batch_checkpoint(path, key: str, state, chunks: list[list[dict]], finals: dict, wall_time: float) -> None:
    """Write a batch's host ``state`` (member axis first), each member's records so far
    (``chunks[j]``), the final host states of the members already finished (``finals``:
    position -> state) and the wall time spent on it to ``path``, atomically."""
    import h5py

    def write(tmp):
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = _BATCH_FORMAT
            f.attrs["fingerprint"] = key
            f.attrs["wall_time"] = float(wall_time)
            _write_state(f.create_group("state"), state)
            for j, member in enumerate(chunks):
                if member:
                    _write_records(f.create_group(f"records/{j}"), member)
            for j, final in finals.items():
                _write_state(f.create_group(f"final/{j}"), final)

    atomic_write(path, write)


def load_batch_checkpoint(path, key: str, state_template, final_template):
    """``(state, records, finals, wall_time)`` from ``path`` (``records``: position -> the
    records of each member that has any; ``finals``: position -> final state), or None if
    there is no file; ``ValueError`` for a checkpoint of another batch or an unreadable file.
    ``state_template`` / ``final_template``: a batch's state / one member's."""
    with _opened(path, key, _BATCH_FORMAT) as f:
        if f is None:
            return None
        records = {int(j): _read_records(g) for j, g in f.get("records", {}).items()}
        finals = {int(j): _read_state(g, final_template) for j, g in f.get("final", {}).items()}
        return _read_state(f["state"], state_template), records, finals, float(f.attrs["wall_time"])


def _write_state(group, state) -> None:
    for field in dataclasses.fields(state):
        group.create_dataset(field.name, data=np.asarray(getattr(state, field.name)))


def _write_records(group, chunks: list[dict]) -> None:
    for name in chunks[0]:
        group.create_dataset(name, data=np.concatenate([c[name] for c in chunks]))


def _read_state(group, template):
    values = {f.name: jnp.asarray(group[f.name][()], getattr(template, f.name).dtype)
              for f in dataclasses.fields(template)}
    return template.replace(**values)


def _read_records(group) -> dict:
    return {name: group[name][()] for name in group}


@contextlib.contextmanager
def _opened(path, key: str, form: str):
    """The open checkpoint file at ``path`` (None if there is none), checked to be of ``form``
    and to carry ``key``; read errors become ``ValueError``."""
    import h5py

    path = pathlib.Path(path)
    if not path.exists():
        yield None
        return
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != form:
                raise ValueError(f"{path}: not a jaxcrush {'batch ' if form == _BATCH_FORMAT else ''}checkpoint")
            if f.attrs["fingerprint"] != key:
                raise ValueError(f"{path}: the checkpoint belongs to another run (other seeds, scene, "
                                 "params, dt or record sizes); remove it or choose another path")
            yield f
    except (OSError, KeyError) as err:
        raise ValueError(f"{path}: unreadable checkpoint ({type(err).__name__}: {err})") from None
