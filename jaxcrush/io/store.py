"""The HDF5 results store (h5py): one file, one group per finished member; layout in
``docs/store.md``.

Every write is atomic: the file is copied beside itself, the new members are added to the
copy, and the copy replaces the file (``os.replace``). A process killed at any moment leaves
either the old file or the new one, never a half-written member, and never loses a member
already stored. (Appending in place would be cheaper, but HDF5 gives no guarantee for a file
whose writer dies mid-write.) The cost, one file copy per write, is small next to a member's
run (a member is ~0.1-1 MB).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil

import numpy as np

from .._params import Params
from .._result import RECORD_FIELDS, Result
from .._scene import Scene
from .._version import __version__
from ..grain.domain import Polytope
from ..grain.fragments import fragments, parts
from ..grain.tessellation import tessellate
from .serialise import atomic_write, params_to_dict, scene_from_dict, scene_to_dict

__all__ = ["FORMAT", "FORMAT_VERSION", "READ_VERSIONS", "UNITS", "write_members", "read_store", "StoredMember", "scene_to_dict",
           "scene_from_dict", "atomic_write"]

FORMAT = "jaxcrush-results"
FORMAT_VERSION = 2
# Version 2 added the bond geometry (``bonds/``) and the units. Version 1 stores are read (their
# bond geometry rebuilt from the stored tessellation) and upgraded when members are added.
READ_VERSIONS = (1, 2)
# The units of the stored quantities (d: the grain's diameter, m: its mass, k*: the bond
# stiffness scale, tau: the time unit sqrt(m / (k* d))); a dataset's ``units`` attribute
# names one of them, or a product of them.
UNITS = {"length": "d", "mass": "m", "time": "tau", "force": "k* d^2", "energy": "k* d^3"}
_SERIES_UNITS = {"time": "tau", "top_displacement": "d", "wall_normal_force": "k* d^2",
                 "wall_tangential_force": "k* d^2", "broken_count": "1", "kinetic_energy": "k* d^3",
                 "elastic_energy": "k* d^3", "dissipated_energy": "k* d^3", "work": "k* d^3",
                 "solver_iterations": "1", "solver_residual": "1", "max_penetration": "d"}
_FINAL_UNITS = {"bond_break_step": "step", "bond_break_mode": "-1 intact, 0 tension, 1 shear t, 2 shear s",
                "displacement": "d", "rotation": "rad"}
_BOND_UNITS = {"cells": "cell index", "centroid": "d", "normal": "1", "area": "d^2"}
_SCALARS = ("fmax", "delta_crit", "status", "steps", "dt", "dt_limit", "record_every", "wall_time",
            "compile_time", "zeta0")
# Scalars added within format version 1, with the value a file written before them means.
_LATER_SCALARS = {"zeta0": np.nan}


@dataclasses.dataclass
class StoredMember:
    """A member read back: its key, label, scene, params, the result's arrays and scalars,
    the tessellation's seeds and domain planes, and its fragments.

    Attributes:
        series: record name -> ``[T, ...]`` array (``Result`` fields).
        final: ``bond_break_step``, ``bond_break_mode`` ``[n_bonds]``; ``displacement``,
            ``rotation`` ``[n_cells, 3]``.
        scalars: ``fmax``, ``delta_crit``, ``status``, ``steps``, ``dt``, ... .
        seeds ``[n_cells, 3]``, domain_normals ``[f, 3]``, domain_offsets ``[f]``.
        fragment_label ``[n_cells]``, fragment_mass ``[n_fragments]``.
        part_label ``[n_cells]``, part_mass ``[n_parts]``: the parts (``grain.fragments.parts``).
        bonds: the bond geometry in the reference configuration (bond ``i`` is the face of
            ``final["bond_break_step"][i]``): ``cells`` ``[n_bonds, 2]`` (p < q), ``centroid``
            ``[n_bonds, 3]`` (d), ``normal`` ``[n_bonds, 3]`` (unit, from p to q), ``area``
            ``[n_bonds]`` (d^2).
    """

    key: str
    label: dict
    scene: Scene
    params: Params
    wall_names: tuple
    series: dict
    final: dict
    scalars: dict
    seeds: np.ndarray
    domain_normals: np.ndarray
    domain_offsets: np.ndarray
    fragment_label: np.ndarray
    fragment_mass: np.ndarray
    part_label: np.ndarray
    part_mass: np.ndarray
    bonds: dict

    def as_result(self):
        """The stored run as a ``Result`` (without the device state)."""
        return Result(**self.series, **self.final, **self.scalars, wall_names=self.wall_names,
                      scene=self.scene, params=self.params)

    def tessellation(self):
        """The member's tessellation, rebuilt from its seeds and domain (deterministic)."""
        return tessellate(self.seeds, Polytope(self.domain_normals, self.domain_offsets))


def write_members(path, entries, config: dict | None = None) -> None:
    """Add finished members to the store at ``path`` (created if missing), atomically.

    Args:
        entries: ``(key, member, result)`` triples: ``member`` a ``Member`` (its tessellation
            gives the seeds, domain and fragments), ``result`` its ``Result``.
        config: the resolved configuration, stored as a JSON attribute when the file is made.
    """
    import h5py

    path = pathlib.Path(path)
    if path.exists():
        read_store(path, members=False)  # refuse a foreign or corrupt file before touching it

    def write(tmp):
        if path.exists():
            shutil.copyfile(path, tmp)
        with h5py.File(tmp, "a") as f:
            if "format" not in f.attrs:
                f.attrs["format"] = FORMAT
                f.attrs["format_version"] = FORMAT_VERSION
                f.attrs["jaxcrush_version"] = __version__
                f.attrs["config"] = json.dumps(config or {})
                f.attrs["units"] = json.dumps(UNITS)
                f.create_group("members")
            if int(f.attrs["format_version"]) < FORMAT_VERSION:
                _upgrade(f)
            for key, member, result in entries:
                if key in f["members"]:
                    raise ValueError(f"{path}: member {key!r} is already stored")
                _write_member(f["members"].create_group(key), member, result)

    atomic_write(path, write)


def _write_member(g, member, result) -> None:
    tess = member.tessellation
    g.attrs["label"] = json.dumps(member.label)
    g.attrs["scene"] = json.dumps(scene_to_dict(result.scene))
    g.attrs["params"] = json.dumps(params_to_dict(result.params))
    g.attrs["wall_names"] = json.dumps(list(result.wall_names))
    for name in _SCALARS:
        g.attrs[name] = getattr(result, name)
    _datasets(g.create_group("series"), {name: getattr(result, name) for name in RECORD_FIELDS}, _SERIES_UNITS)
    _datasets(g.create_group("final"), {name: getattr(result, name) for name in _FINAL_UNITS}, _FINAL_UNITS)
    grain = g.create_group("tessellation")
    _datasets(grain, {"seeds": tess.seeds, "domain_normals": tess.domain.normals,
                      "domain_offsets": tess.domain.offsets}, {"seeds": "d", "domain_normals": "1", "domain_offsets": "d"})
    _write_bonds(g, tess)
    frags, split = fragments(tess, result.bond_break_step < 0), parts(tess, result.bond_break_step < 0)
    _datasets(g, {"fragment_label": frags.label, "fragment_mass": frags.mass, "part_label": split.label,
                  "part_mass": split.mass},
              {"fragment_label": "fragment index", "fragment_mass": "m", "part_label": "part index", "part_mass": "m"})


def _parts_of(g) -> dict:
    """A member's parts: stored, or (files written before they were) from its tessellation."""
    if "part_label" in g:
        return dict(part_label=g["part_label"][()], part_mass=g["part_mass"][()])
    split = parts(_tessellation_of(g), g["final/bond_break_step"][()] < 0)
    return dict(part_label=split.label, part_mass=split.mass)


def _datasets(group, arrays: dict, units: dict) -> None:
    for name, value in arrays.items():
        group.create_dataset(name, data=value).attrs["units"] = units.get(name, "1")


def _bond_geometry(tess) -> dict:
    return {"cells": tess.face_cells, "centroid": tess.face_centroid, "normal": tess.face_normal,
            "area": tess.face_area}


def _write_bonds(g, tess) -> None:
    _datasets(g.create_group("bonds"), _bond_geometry(tess), _BOND_UNITS)


def _upgrade(f) -> None:
    """Bring a version-1 store (open for writing) to this version: each member's bond geometry,
    rebuilt from its stored tessellation."""
    for key in f["members"]:
        g = f["members"][key]
        if "bonds" not in g:
            _write_bonds(g, _tessellation_of(g))
    f.attrs["units"] = json.dumps(UNITS)
    f.attrs["format_version"] = FORMAT_VERSION


def _tessellation_of(g):
    return tessellate(g["tessellation/seeds"][()], Polytope(g["tessellation/domain_normals"][()],
                                                            g["tessellation/domain_offsets"][()]))


def read_store(path, members: bool = True):
    """``(attributes, {key: StoredMember})`` of the store at ``path``; a clear ``ValueError``
    for a missing, foreign, corrupt or newer-format file. ``members=False`` checks the file
    and returns only the attributes and the stored keys."""
    import h5py

    path = pathlib.Path(path)
    if not path.exists():
        raise ValueError(f"{path}: no such results file")
    try:
        with h5py.File(path, "r") as f:
            attrs = dict(f.attrs)
            if attrs.get("format") != FORMAT:
                raise ValueError(f"{path}: not a jaxcrush results file (no format attribute {FORMAT!r})")
            version = int(attrs.get("format_version", -1))
            if version not in READ_VERSIONS:
                raise ValueError(f"{path}: results format version {version}, written by jaxcrush "
                                 f"{attrs.get('jaxcrush_version')}; this jaxcrush reads versions "
                                 f"{', '.join(map(str, READ_VERSIONS))}")
            attrs["config"] = json.loads(attrs["config"])
            attrs["units"] = json.loads(attrs["units"]) if "units" in attrs else UNITS
            keys = sorted(f["members"])
            if not members:
                return attrs, keys
            return attrs, {k: _read_member(k, f["members"][k]) for k in keys}
    except (OSError, KeyError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: unreadable or corrupt results file ({type(err).__name__}: {err})") from None


def _read_member(key, g) -> StoredMember:
    scalars = {k: g.attrs[k] if k in g.attrs or k not in _LATER_SCALARS else _LATER_SCALARS[k] for k in _SCALARS}
    scalars["status"] = str(scalars["status"])
    return StoredMember(
        key=key,
        label=json.loads(g.attrs["label"]),
        scene=scene_from_dict(json.loads(g.attrs["scene"])),
        params=Params(**{k: (np.asarray(v) if isinstance(v, list) else v)
                         for k, v in json.loads(g.attrs["params"]).items()}),
        wall_names=tuple(json.loads(g.attrs["wall_names"])),
        series={k: g["series"][k][()] for k in g["series"]},
        final={k: g["final"][k][()] for k in g["final"]},
        scalars=scalars,
        seeds=g["tessellation/seeds"][()],
        domain_normals=g["tessellation/domain_normals"][()],
        domain_offsets=g["tessellation/domain_offsets"][()],
        fragment_label=g["fragment_label"][()],
        fragment_mass=g["fragment_mass"][()],
        **_parts_of(g),
        bonds=({k: g["bonds"][k][()] for k in g["bonds"]} if "bonds" in g else _bond_geometry(_tessellation_of(g))),
    )
