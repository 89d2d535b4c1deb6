"""Preparing a run (host side): validate the inputs, build the host model with its time step,
move it to the device."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_real
from .._params import Params
from .._scene import Scene
from ..grain.tessellation import Tessellation
from ..dynamics import kernel
from ..dynamics.contacts import point_compliance
from .build import build_model, to_device
from .mass_scaling import scale_masses
from .stability import jacobi_lambda_max, stability_limit

__all__ = ["prepare", "prepare_host", "host_model", "choose_dt", "with_time_step", "cast_params",
           "check_dt_safety", "check_dt", "check_inputs", "check_loading", "steps_per_record", "DT_SAFETY",
           "IMPLICIT_SPRINGS_STEP"]

DT_SAFETY = 0.9  # the default time step, as a fraction of the explicit stability limit
# With implicit springs (Scene.bond_springs) no step is unstable; dt_limit is then this many times
# the springs' explicit limit: the largest step measured to keep Fmax and delta_crit
# (benchmarks/RESULTS.md, "Implicit springs").
IMPLICIT_SPRINGS_STEP = 4.0


def prepare(tessellation, scene, params=None, *, dt=None, dt_safety: float = DT_SAFETY, force_dt: bool = False):
    """Validate and build everything a run needs: ``(model, params, dt_info)``, the model on
    the device in the scene's dtype (see ``prepare_host``)."""
    host, params, info = prepare_host(tessellation, scene, params, dt=dt, dt_safety=dt_safety, force_dt=force_dt)
    return to_device(host, jnp.dtype(scene.dtype)), params, info


def prepare_host(tessellation, scene, params=None, *, dt=None, dt_safety: float = DT_SAFETY, force_dt: bool = False):
    """Validate and build the host (numpy) model with ``dt`` (default ``dt_safety`` times the
    stability limit) and the Jacobi step set: ``(model, params, dt_info)``. A ``dt`` above the
    limit is refused unless ``force_dt``.
    """
    check_dt_safety(dt_safety)
    check_dt(dt)
    host, params, info = host_model(tessellation, scene, params)
    dt = choose_dt(dt, dt_safety, info, force_dt)
    host, info = with_time_step(host, scene, params, info, dt)
    return host, params, info


def check_dt_safety(dt_safety) -> None:
    check_real("dt_safety", dt_safety, low=0.0, high=1.0, high_open=False)


def check_dt(dt) -> None:
    """Refuse a ``dt`` that is neither None (the default step) nor a finite number > 0 (before any work)."""
    check_real("dt", dt, low=0.0, none=True)


def check_inputs(tessellation, scene, params) -> None:
    """Refuse arguments of the wrong kind by name, before anything is built."""
    if not isinstance(tessellation, Tessellation):
        raise ValueError(f"tessellation must be a Tessellation (jc.tessellate_cylinder, jc.tessellate), "
                         f"got {type(tessellation).__name__}")
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a Scene (jc.Scene.diametral, ...), got {type(scene).__name__}")
    if params is not None and not isinstance(params, Params):
        raise ValueError(f"params must be a Params or None (the case's), got {type(params).__name__}")
    if scene.solver.kernel == "native" and (why := kernel.unsupported(scene)) is not None:
        raise ValueError(f"Solver(kernel='native') does not run this scene's {why}; "
                         "use kernel='auto' (the XLA program where the kernel does not apply) or 'xla'")


def host_model(tessellation, scene, params=None):
    """Validate and build the host model, before a time step is chosen: ``(model, params,
    info)``, ``info`` with the largest step ``dt_limit``: the explicit stability limit, or with
    implicit springs ``IMPLICIT_SPRINGS_STEP`` times the springs' explicit limit (an accuracy
    bound: no step is unstable there), with that explicit limit as ``dt_explicit``; with
    ``Scene.mass_scaling`` the limits of the scaled model (``mass_scaling.scale_masses``)."""
    check_inputs(tessellation, scene, params)
    params = Params.for_case(scene.case) if params is None else params
    params.check(scene)
    host = build_model(tessellation, scene)
    implicit = scene.bond_damping == "implicit"
    info = stability_limit(host, params, scene.bond_tangential, scene.bond_forces == "energy", implicit)
    if scene.mass_scaling != 1.0:
        host, info = scale_masses(host, params, scene, info)
    info["dt_explicit"] = info["dt_limit"]
    if scene.bond_springs == "implicit":
        info["dt_limit"] = IMPLICIT_SPRINGS_STEP * info["dt_explicit"]
        info["dt_limit_is"] = f"the implicit springs' step limit ({IMPLICIT_SPRINGS_STEP:g}x their explicit limit)"
    return host, params, info


def choose_dt(dt, dt_safety: float, info: dict, force_dt: bool = False) -> float:
    """``dt``, or ``dt_safety * info["dt_limit"]`` when None; a ``dt`` above the limit is
    refused unless ``force_dt`` (``info`` from ``host_model``)."""
    check_dt(dt)
    limit = info["dt_limit"]
    if dt is None:
        return dt_safety * limit
    what = info.get("dt_limit_is", "the explicit stability limit")
    if dt > limit and not force_dt:
        raise ValueError(
            f"dt={dt:.4g} is above {what} {limit:.4g} (by a factor "
            f"{dt / limit:.3g}); use dt <= {limit:.4g} or pass force_dt=True"
        )
    if dt > limit:
        # An unstable explicit step need not blow up: it can run to a normal end, wrong.
        warnings.warn(f"dt={dt:.4g} is {dt / limit:.3g}x {what} {limit:.4g} "
                      "(force_dt=True): the results may be wrong without any sign of divergence; the "
                      "result's dt and dt_limit record it", stacklevel=3)
    return float(dt)


def with_time_step(host, scene, params, info, dt: float):
    """``host`` (from ``host_model``) with the time step ``dt`` and the Jacobi step that
    goes with it set, and ``info`` with ``dt`` and ``jacobi_lambda_max`` added."""
    implicit = scene.bond_damping == "implicit"
    dashpots = (dict(params=params, tangential=scene.bond_tangential, dt=dt, frame_terms=scene.bond_forces == "energy",
                     springs=scene.theta if scene.bond_springs == "implicit" else 0.0)
                if implicit else None)
    compliance = None
    if scene.contact_stiffness is not None:
        compliance = point_compliance(scene, float(params.k_n), host.bond_area, host.bond_length,
                                      host.face_mask.sum(axis=1), dt)
    lam = jacobi_lambda_max(host, scene.cell_friction, scene.wall_friction, dashpots, compliance)
    host = host.replace(dt=np.asarray(dt), jacobi_step=np.asarray(scene.solver.relaxation / lam))
    return host, {**info, "dt": float(dt), "jacobi_lambda_max": lam}


def cast_params(params, dtype):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), params)


def check_loading(scene) -> int:
    """The index of the scene's loading (first moving) wall; refuses a scene without one."""
    if scene.loading_wall is None:
        raise ValueError("simulate needs a moving wall to load the grain; the scene has none")
    return scene.loading_wall


def steps_per_record(record_interval: float, velocity: float, dt: float) -> int:
    """Steps between records: the loading wall travels ``record_interval`` (at least 1 step:
    an interval below one step's travel is warned about, and the records come once per step)."""
    travel = velocity * dt
    if record_interval < 0.5 * travel:
        warnings.warn(f"record_interval {record_interval:g} d is below one time step's wall travel "
                      f"({travel:.3g} d at dt = {dt:.3g}): the records come once per step "
                      f"(every {travel:.3g} d)", stacklevel=3)
    return max(1, int(round(record_interval / travel)))
