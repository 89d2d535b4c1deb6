"""Plain-data forms of a Scene and Params (for HDF5 attributes and JSON) and atomic file writes."""

from __future__ import annotations

import dataclasses
import os
import pathlib

import numpy as np

from .._params import Params
from .._scene import Scene, Solver, Wall

__all__ = ["scene_to_dict", "scene_from_dict", "params_to_dict", "atomic_write"]


def scene_to_dict(scene: Scene) -> dict:
    out = dataclasses.asdict(scene)
    out["walls"] = [dataclasses.asdict(w) for w in scene.walls]
    return out


def scene_from_dict(d: dict) -> Scene:
    d = dict(d)
    d["walls"] = tuple(Wall(**{**w, "normal": tuple(w["normal"])}) for w in d["walls"])
    d["solver"] = Solver(**d["solver"])
    if d.get("gravity") is not None:
        d["gravity"] = tuple(d["gravity"])
    return Scene(**d)


def params_to_dict(params: Params) -> dict:
    return {f.name: np.asarray(getattr(params, f.name), float).tolist() for f in dataclasses.fields(params)}


def atomic_write(path, write) -> None:
    """Call ``write(tmp_path)`` then move the file into place atomically (same directory)."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
