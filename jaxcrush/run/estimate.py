"""``jaxcrush info``: what a run will be before it runs (grain, dt, steps, memory, time)."""

from __future__ import annotations

import time

import jax
import numpy as np

from .._scene import Scene
from ..dynamics.scan import run_records
from ..dynamics.state import initial_state
from ..grain.tessellation import tessellate_cylinder
from ..model.prepare import DT_SAFETY, cast_params, prepare

__all__ = ["describe"]


def _nbytes(tree) -> int:
    return sum(int(np.asarray(x).nbytes) for x in jax.tree_util.tree_leaves(tree))


def describe(cells: int, seed: int, case: str, dtype: str, max_displacement: float, probe_steps: int = 20) -> str:
    """A text report; the run time is extrapolated from ``probe_steps`` measured steps."""
    t0 = time.perf_counter()
    tess = tessellate_cylinder(cells, seed=seed)
    t_tess = time.perf_counter() - t0
    scene = Scene.diametral(case, dtype=dtype)
    model, params, info = prepare(tess, scene)
    dev_params = cast_params(params, jax.numpy.dtype(dtype))
    state = initial_state(model, scene)
    steps = int(np.ceil(max_displacement / (float(params.velocity) * info["dt"])))
    t0 = time.perf_counter()
    chunk = run_records.lower(scene, model, dev_params, state, 1, probe_steps).compile()
    compile_s = time.perf_counter() - t0
    state, _ = chunk(model, dev_params, state)
    jax.block_until_ready(state)
    t0 = time.perf_counter()
    state, _ = chunk(model, dev_params, state)
    jax.block_until_ready(state)
    per_step = (time.perf_counter() - t0) / probe_steps
    faces = np.bincount(tess.face_cells.ravel(), minlength=tess.n_cells)
    points = int(np.asarray(model.face_mask).sum()) + int(np.asarray(model.wall_mask).sum())
    return "\n".join([
        f"grain: prism d=1, t=0.5, 290 sides, N={tess.n_cells} cells (seed {seed}), {tess.n_faces} bonds, "
        f"{faces.mean():.1f} neighbours per cell, cell volume {tess.volume.mean():.3g} +- {tess.volume.std():.2g} "
        f"(tessellated in {t_tess:.2f} s)",
        f"scene: diametral, case {case}, {dtype}; {points} contact points "
        f"({int(np.asarray(model.wall_mask).sum())} on the walls)",
        f"dt = {info['dt']:.4g} ({DT_SAFETY:g} x the stability limit {info['dt_limit']:.4g}); up to {steps} steps to "
        f"{max_displacement:g} d (a run usually stops at the force drop, at about half of that)",
        f"memory: model {_nbytes(model) / 2**20:.1f} MiB, state {_nbytes(state) / 2**20:.1f} MiB on "
        f"{jax.devices()[0].platform}",
        f"time: compile {compile_s:.1f} s, {per_step * 1e3:.2f} ms per step measured over {probe_steps} steps: "
        f"at most {steps * per_step / 60:.1f} min for the run",
    ])
