"""jaxcrush: grain crushing with rigid Voronoi cells, cohesive bonds and contact dynamics in JAX."""

from ._domain import Box, Polytope, Prism
from ._params import Params
from ._scene import Scene, Solver, Wall
from ._seeds import random_seeds
from ._simulate import Result, simulate
from ._state import State
from ._tessellation import Tessellation, tessellate, tessellate_cylinder

__version__ = "0.1.0"

__all__ = [
    "Box",
    "Params",
    "Polytope",
    "Prism",
    "Result",
    "Scene",
    "Solver",
    "State",
    "Tessellation",
    "Wall",
    "simulate",
    "random_seeds",
    "tessellate",
    "tessellate_cylinder",
]
