"""TOML sweep configurations: parsed, checked and expanded into ensemble members before
anything runs or is written.

A configuration has four sections; every key is optional (defaults below). In ``[grain]``,
``[scene]`` and ``[params]`` a list is a grid axis: the sweep is the Cartesian product of
all lists, in the order of the keys below (``seed`` varies fastest). ::

    [grain]             # the paper's prism, d = 1
    cells = 300         # int >= 20 (or a list)
    seed = [0, 1, 2]    # tessellation seeds: the replicates (int or list)
    thickness = 0.5

    [scene]
    kind = "diametral"  # "diametral", "three_contacts" or "four_contacts"
    alpha_deg = 0.0     # lateral-contact half angle (three/four contacts), degrees
    gap = 0.0           # lateral walls shifted away, in units of gap_unit
    gap_unit = "d"      # "d", or "zeta0": the top displacement at the unshifted run's peak
    case = "A"          # "A" or "B" (or ["A", "B"])
    dtype = "float64"
    # any other Scene field: bond_damping, bond_springs, bond_forces, points_per_face, contact_stiffness,
    # theta, contact_law, contact_correction, wall_window, mass_scaling; solver_max_iter, solver_method,
    # solver_tol, solver_relaxation, solver_spectral_radius, solver_delay, solver_restart,
    # solver_kernel, solver_coefficients, solver_wall_multiplicity

    [params]            # any Params field (defaults: the case's values)
    sigma_n = [5e-3, 1e-2]

    [run]               # simulate's run control (scalars only; defaults: jaxcrush.RunControl)
    max_displacement = 3e-3
    # stop_after_peak, record_interval, records_per_chunk
    batch_size = 1      # members per batch (rounded up to a multiple of the devices)
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math

from .._params import Params
from .._result import RunControl
from .._scene import Scene, default_bond_damping, default_solver

__all__ = ["SCHEMA", "parse_config", "expand", "MemberSpec"]

_NUMBER = (int, float)
_SCENE_FIELDS = ("bond_damping", "bond_springs", "bond_breakage", "bond_forces", "points_per_face", "contact_stiffness", "theta",
                 "contact_law", "contact_correction", "wall_window", "mass_scaling")
_SOLVER_FIELDS = ("max_iter", "method", "tol", "relaxation", "spectral_radius", "delay", "restart", "kernel",
                  "coefficients", "wall_multiplicity")

# section -> key -> (allowed types, default, grid axis allowed)
SCHEMA = {
    "grain": {"cells": (int, 300, True), "seed": (int, 0, True), "thickness": (_NUMBER, 0.5, False)},
    "scene": {
        "kind": (str, "diametral", True), "alpha_deg": (_NUMBER, 0.0, True), "gap": (_NUMBER, 0.0, True),
        "gap_unit": (str, "d", True), "case": (str, "A", True), "dtype": (str, "float64", False),
        **{k: ((str, int, float), None, True) for k in _SCENE_FIELDS},
        **{f"solver_{k}": ((str, int, float), None, True) for k in _SOLVER_FIELDS},
    },
    "params": {f.name: (_NUMBER, None, True) for f in dataclasses.fields(Params)},
    "run": {"max_displacement": (_NUMBER, RunControl.max_displacement, False),
            "stop_after_peak": (_NUMBER, RunControl.stop_after_peak, False),
            "record_interval": (_NUMBER, RunControl.record_interval, False),
            "records_per_chunk": (int, RunControl.records_per_chunk, False),
            "batch_size": (int, 1, False)},
}
_KINDS = ("diametral", "three_contacts", "four_contacts")


@dataclasses.dataclass(frozen=True)
class MemberSpec:
    """One grid point: ``label`` (the grid values), and how to build its member."""

    key: str
    label: dict
    cells: int
    seed: int
    thickness: float
    scene: Scene
    params: Params


def _closest(name, options) -> str:
    match = difflib.get_close_matches(name, list(options), n=1, cutoff=0.5)
    return f" (did you mean {match[0]!r}?)" if match else ""


def parse_config(config: dict) -> dict:
    """The configuration with every key checked and defaults filled in: a ``ValueError``
    naming the first unknown section or key (with the closest valid one) or bad value."""
    if not isinstance(config, dict):
        raise ValueError(f"a configuration is a table of sections, got {type(config).__name__}")
    out = {}
    for section in config:
        if section not in SCHEMA:
            raise ValueError(f"unknown section [{section}]{_closest(section, SCHEMA)}; sections: {list(SCHEMA)}")
        if not isinstance(config[section], dict):
            raise ValueError(f"[{section}] must be a table of keys, got {config[section]!r}")
    for section, keys in SCHEMA.items():
        given = config.get(section, {})
        for key in given:
            if key not in keys:
                raise ValueError(f"unknown key {section}.{key}{_closest(key, keys)}; valid keys: {sorted(keys)}")
        out[section] = {}
        for key, (types, default, axis) in keys.items():
            value = given.get(key, default)
            values = value if isinstance(value, list) else [value]
            if isinstance(value, list) and not axis:
                raise ValueError(f"{section}.{key} takes one value, not a list (got {value!r})")
            if isinstance(value, list) and not value:
                raise ValueError(f"{section}.{key}: an empty list")
            for v in values:
                if v is None and default is None:
                    continue
                if isinstance(v, bool) or not isinstance(v, types):
                    raise ValueError(f"{section}.{key} must be {_type_names(types)}, got {v!r}")
                if isinstance(v, float) and not math.isfinite(v):
                    raise ValueError(f"{section}.{key} must be finite, got {v!r}")
            out[section][key] = value
    _check_values(out)
    return out


def _type_names(types) -> str:
    types = types if isinstance(types, tuple) else (types,)
    return " or ".join({int: "an integer", float: "a number", str: "a string"}[t] for t in types)


def _check_values(cfg) -> None:
    def each(section, key):
        v = cfg[section][key]
        return v if isinstance(v, list) else [v]

    for n in each("grain", "cells"):
        if n < 20:
            raise ValueError(f"grain.cells must be >= 20, got {n}")
    for s in each("grain", "seed"):
        if s < 0:
            raise ValueError(f"grain.seed must be >= 0, got {s}")
    if not cfg["grain"]["thickness"] > 0:
        raise ValueError(f"grain.thickness must be > 0, got {cfg['grain']['thickness']}")
    for kind in each("scene", "kind"):
        if kind not in _KINDS:
            raise ValueError(f"scene.kind must be one of {_KINDS}, got {kind!r}{_closest(kind, _KINDS)}")
    if cfg["run"]["records_per_chunk"] < 1:
        raise ValueError(f"run.records_per_chunk must be >= 1, got {cfg['run']['records_per_chunk']}")
    if cfg["run"]["batch_size"] < 1:
        raise ValueError(f"run.batch_size must be >= 1, got {cfg['run']['batch_size']}")
    # Every grid point's Scene and Params are built (their own checks name the field) now.
    expand(cfg)


def expand(cfg: dict) -> list[MemberSpec]:
    """The grid's members (of a parsed configuration), in a fixed order (``seed`` fastest)."""
    axes = []
    for section in ("grain", "scene", "params"):
        for key, value in cfg[section].items():
            if value is not None:
                axes.append((section, key, value if isinstance(value, list) else [value]))
    axes.sort(key=lambda a: a[0:2] == ("grain", "seed"))
    specs = []
    for i, combo in enumerate(itertools.product(*(a[2] for a in axes))):
        point = {(s, k): v for (s, k, _), v in zip(axes, combo)}
        label = {k: v for (s, k, vals), v in zip(axes, combo) if len(vals) > 1 or k in ("cells", "seed")}
        scene, params = _build(point, cfg)
        specs.append(MemberSpec(key=f"m{i:05d}", label=label, cells=point[("grain", "cells")],
                                seed=point[("grain", "seed")], thickness=float(cfg["grain"]["thickness"]),
                                scene=scene, params=params))
    return specs


def _build(point, cfg):
    get = {k: v for (s, k), v in point.items() if s == "scene"}
    kind, case = get.pop("kind"), get.pop("case")
    alpha, gap, gap_unit = math.radians(get.pop("alpha_deg")), get.pop("gap"), get.pop("gap_unit")
    solver = {k[len("solver_"):]: get.pop(k) for k in list(get) if k.startswith("solver_")}
    where = f"scene at {_describe(point)}"
    try:
        extra = dict(get, dtype=cfg["scene"]["dtype"])
        if solver:
            damping = get.get("bond_damping") or default_bond_damping(case)
            extra["solver"] = default_solver(case, damping, get.get("bond_springs") or "explicit", **solver)
        if kind == "diametral":
            if alpha != 0 or gap != 0:
                raise ValueError("the diametral scene takes no alpha_deg or gap (use three_contacts)")
            scene = Scene.diametral(case, **extra)
        elif kind == "three_contacts":
            scene = Scene.three_contacts(alpha, case, gap, gap_unit, **extra)
        else:
            scene = Scene.four_contacts(alpha, case, gap, gap_unit, **extra)
        params = Params.for_case(case, **{k: v for (s, k), v in point.items() if s == "params"})
        params.check(scene)
    except (ValueError, TypeError) as err:
        raise ValueError(f"{where}: {err}") from None
    return scene, params


def _describe(point) -> str:
    return ", ".join(f"{s}.{k}={v!r}" for (s, k), v in point.items())
