"""jaxcrush: grain crushing with rigid Voronoi cells, cohesive bonds and contact dynamics in JAX.

Importing jaxcrush turns on JAX's 64-bit mode (``jax_enable_x64``): the default precision of a
``Scene`` is float64, and float32 scenes cast everything explicitly.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._params import Params
from ._result import JITTER_WARNING, ForceJitterWarning, Result, RunControl
from ._scene import MASS_SCALING_MAX, Scene, Solver, Wall, default_bond_damping, default_bond_forces, default_solver
from ._version import __version__
from .dynamics.state import State
from .dynamics.step import StepInfo
from .grain.domain import Box, Polytope, Prism
from .grain.fragments import Fragments, fragments
from .grain.seeds import random_seeds
from .grain.tessellation import Tessellation, tessellate, tessellate_cylinder
from .run.ensemble import Member, simulate_ensemble
from .run.gradients import EnsembleSensitivity, FmaxObjective, Sensitivity, ensemble_fmax_and_grad, fmax_and_grad
from .run.simulate import simulate
from .run.stepping import init, step
from .study.analysis import LIGAMENT, classify_pattern, crack_surface, damage_zone_width, parts, percolation
from .study.study import Study, run_study

__all__ = [
    "Box",
    "EnsembleSensitivity",
    "FmaxObjective",
    "ForceJitterWarning",
    "Fragments",
    "Member",
    "classify_pattern",
    "crack_surface",
    "damage_zone_width",
    "ensemble_fmax_and_grad",
    "fmax_and_grad",
    "fragments",
    "init",
    "JITTER_WARNING",
    "LIGAMENT",
    "MASS_SCALING_MAX",
    "parts",
    "percolation",
    "Params",
    "Polytope",
    "Prism",
    "__version__",
    "Result",
    "RunControl",
    "Sensitivity",
    "Scene",
    "Solver",
    "State",
    "StepInfo",
    "Study",
    "Tessellation",
    "Wall",
    "default_bond_damping",
    "default_bond_forces",
    "default_solver",
    "simulate",
    "simulate_ensemble",
    "step",
    "random_seeds",
    "run_study",
    "tessellate",
    "tessellate_cylinder",
]
