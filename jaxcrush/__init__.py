"""jaxcrush: grain crushing with rigid Voronoi cells, cohesive bonds and contact dynamics in JAX.

Importing jaxcrush turns on JAX's 64-bit mode (``jax_enable_x64``): the default precision of a
``Scene`` is float64, and float32 scenes cast everything explicitly.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._analysis import (Fragments, classify_pattern, crack_surface, damage_zone_width, fragments,
                        percolation)
from ._domain import Box, Polytope, Prism
from ._ensemble import Member, simulate_ensemble
from ._gradients import EnsembleSensitivity, FmaxObjective, Sensitivity, ensemble_fmax_and_grad, fmax_and_grad
from ._params import Params
from ._scene import Scene, Solver, Wall, default_bond_damping, default_solver
from ._seeds import random_seeds
from ._simulate import Result, simulate
from ._state import State
from ._study import Study, run_study
from ._tessellation import Tessellation, tessellate, tessellate_cylinder

__version__ = "0.1.0"

__all__ = [
    "Box",
    "EnsembleSensitivity",
    "FmaxObjective",
    "Fragments",
    "Member",
    "classify_pattern",
    "crack_surface",
    "damage_zone_width",
    "ensemble_fmax_and_grad",
    "fmax_and_grad",
    "fragments",
    "percolation",
    "Params",
    "Polytope",
    "Prism",
    "Result",
    "Sensitivity",
    "Scene",
    "Solver",
    "State",
    "Study",
    "Tessellation",
    "Wall",
    "default_bond_damping",
    "default_solver",
    "simulate",
    "simulate_ensemble",
    "random_seeds",
    "run_study",
    "tessellate",
    "tessellate_cylinder",
]
