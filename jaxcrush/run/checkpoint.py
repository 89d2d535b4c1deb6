"""Checkpoints of a long single run: its state and records every K chunks (HDF5, atomic).

A run resumed from a checkpoint continues with the same compiled chunk from the same state
(stored exactly, in its own dtype), so it ends with the same result as an uninterrupted run.
A checkpoint records a fingerprint of the run (seeds, scene, params, dt, record and chunk
sizes) and is refused for any other run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib

import jax.numpy as jnp
import numpy as np

from ..io.serialise import atomic_write, params_to_dict, scene_to_dict

__all__ = ["fingerprint", "save_checkpoint", "load_checkpoint", "beside"]

_FORMAT = "jaxcrush-checkpoint"


def fingerprint(tessellation, scene, params, dt: float, record_every: int, records_per_chunk: int) -> str:
    """A digest of everything that determines a run's chunks."""
    payload = json.dumps(dict(scene=scene_to_dict(scene), params=params_to_dict(params), dt=float(dt).hex(),
                              record_every=record_every, records_per_chunk=records_per_chunk), sort_keys=True)
    digest = hashlib.sha256(payload.encode())
    digest.update(np.ascontiguousarray(tessellation.seeds, float).tobytes())
    return digest.hexdigest()


def beside(path, name: str) -> pathlib.Path:
    """The path of a related run's checkpoint next to ``path``: ``run.h5`` -> ``run.<name>.h5``."""
    path = pathlib.Path(path)
    return path.with_name(f"{path.stem}.{name}{path.suffix}")


def save_checkpoint(path, key: str, state, chunks: list[dict]) -> None:
    """Write the host ``state`` and the records so far (``chunks``) to ``path``, atomically."""
    import h5py

    def write(tmp):
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = _FORMAT
            f.attrs["fingerprint"] = key
            for field in dataclasses.fields(state):
                f.create_dataset(f"state/{field.name}", data=np.asarray(getattr(state, field.name)))
            for name in chunks[0]:
                f.create_dataset(f"records/{name}", data=np.concatenate([c[name] for c in chunks]))

    atomic_write(path, write)


def load_checkpoint(path, key: str, state_template):
    """``(state, records)`` from ``path`` or None if there is no file; ``ValueError`` for a
    checkpoint of another run or an unreadable file."""
    import h5py

    path = pathlib.Path(path)
    if not path.exists():
        return None
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != _FORMAT:
                raise ValueError(f"{path}: not a jaxcrush checkpoint")
            if f.attrs["fingerprint"] != key:
                raise ValueError(f"{path}: the checkpoint belongs to another run (other seeds, scene, "
                                 "params, dt or record sizes); remove it or choose another path")
            values = {}
            for field in dataclasses.fields(state_template):
                like = getattr(state_template, field.name)
                values[field.name] = jnp.asarray(f[f"state/{field.name}"][()], like.dtype)
            records = {name: f[f"records/{name}"][()] for name in f["records"]}
    except (OSError, KeyError) as err:
        raise ValueError(f"{path}: unreadable checkpoint ({type(err).__name__}: {err})") from None
    return state_template.replace(**values), records
