"""The time stepping as a pair of pure functions, for loops of your own.

``init`` builds what a run needs (the device model in the scene's dtype, the parameters cast
to it, the grain at rest) and ``step`` advances a state by one time step: pure, jit-able
(``scene`` static), vmap-able over parameters and states and differentiable, the way jax-md's
``init_fn`` / ``apply_fn`` or MJX's ``mjx.step`` are used. ``simulate`` is a loop over the same
step with the stop rules, records, checkpoints and the result on top::

    model, params, state = jc.init(tess, scene)
    advance = jax.jit(jc.step, static_argnums=0)
    state, info = advance(scene, model, params, state)
    force = info.wall_impulse / model.dt          # [walls, 3] on the grain, world frame

(``notebooks/01_quickstart`` writes a ``lax.scan`` over it.)
"""

from __future__ import annotations

import jax.numpy as jnp

from .._params import Params
from .._scene import Scene
from ..dynamics.state import State, initial_state
from ..dynamics.step import StepInfo
from ..dynamics.step import step as _step
from ..grain.tessellation import Tessellation
from ..model.build import Model
from ..model.prepare import DT_SAFETY, cast_params, prepare

__all__ = ["init", "step"]


def init(tessellation: Tessellation, scene: Scene, params: Params | None = None, *, dt: float | None = None,
         dt_safety: float = DT_SAFETY, force_dt: bool = False) -> tuple[Model, Params, State]:
    """``(model, params, state)``: the model on the device in ``scene.dtype`` with its time step
    ``model.dt`` (``dt``, ``dt_safety`` and ``force_dt`` as in ``simulate``), the parameters
    (None: the case's) cast to that dtype, and the grain at rest in its reference configuration."""
    # prepare checks every argument before it builds anything.
    model, params, _ = prepare(tessellation, scene, params, dt=dt, dt_safety=dt_safety, force_dt=force_dt)
    return model, cast_params(params, jnp.dtype(scene.dtype)), initial_state(model, scene)


def step(scene: Scene, model: Model, params: Params, state: State) -> tuple[State, StepInfo]:
    """``(state, info)`` one time step ``model.dt`` later (``dynamics.step``): ``info`` holds
    the step's wall impulses ``[walls, 3]`` (on the grain, world frame), the solver's
    iterations and residual and the largest predicted overlap. Pure: jit it with ``scene``
    static (``jax.jit(jc.step, static_argnums=0)``), vmap it over ``params`` and ``state``."""
    return _step(scene, model, params, state)
