"""A sweep: a configuration's grid run as an ensemble into an HDF5 store, resumable."""

from __future__ import annotations

import json
import pathlib

import jax

from .config import expand, parse_config
from ..run.checkpoint import remove_checkpoints
from ..run.ensemble import Member, simulate_ensemble
from ..io.store import read_store, write_members
from ..grain.tessellation import tessellate_cylinder

__all__ = ["run_sweep", "load_toml"]


def load_toml(path) -> dict:
    """The parsed (checked) configuration of a TOML file."""
    import tomllib

    path = pathlib.Path(path)
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such configuration file") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: not valid TOML ({err})") from None
    return parse_config(raw)


def run_sweep(cfg: dict, out, *, resume: bool = False, progress: bool = True, log=print,
              processes: int = 1) -> list[str]:
    """Run the members of the parsed configuration ``cfg`` missing from the store ``out``
    (all of them unless ``resume``), storing each as it finishes; returns the keys run.
    ``processes``: worker processes (``simulate_ensemble``); this process alone writes.

    An existing store is refused without ``resume``, and with ``resume`` when it was written
    for another configuration. Ctrl-C stops the sweep; every finished member stays stored, and
    the running batches' checkpoints stay in ``<out>.checkpoints`` (single-process runs), from
    which ``resume`` continues them; the folder goes when the sweep has run every member.
    """
    out = pathlib.Path(out)
    specs = expand(cfg)
    done = set()
    if out.exists():
        if not resume:
            raise ValueError(f"{out} exists; pass --resume to run only its missing members, or choose "
                             "another output")
        attrs, done = read_store(out, members=False)
        if json.dumps(attrs["config"], sort_keys=True) != json.dumps(cfg, sort_keys=True):
            raise ValueError(f"{out} was written for another configuration; --resume needs the same one")
        done = set(done)
    todo = [s for s in specs if s.key not in done]
    log(f"{len(specs)} members in the grid, {len(done)} already stored, {len(todo)} to run")
    members = [Member(tessellate_cylinder(s.cells, s.seed, thickness=s.thickness), s.scene, s.params,
                      label=s.label) for s in todo]

    def store(i, result):
        if jax.process_index() != 0:  # one writer in a multi-process run (every process has every result)
            return
        write_members(out, [(todo[i].key, members[i], result)], config=cfg)
        log(f"  {todo[i].key} {todo[i].label}: Fmax {result.fmax:.4g} at {result.delta_crit:.3g} d, "
            f"{result.status}")

    run = cfg["run"]
    checkpoints = out.with_name(f"{out.name}.checkpoints") if jax.process_count() == 1 else None
    simulate_ensemble(members, batch_size=run["batch_size"], max_displacement=run["max_displacement"],
                      stop_after_peak=run["stop_after_peak"], record_interval=run["record_interval"],
                      records_per_chunk=run["records_per_chunk"], on_result=store, progress=progress,
                      processes=processes, checkpoint_dir=checkpoints)
    remove_checkpoints(checkpoints)
    return [s.key for s in todo]
