"""jaxcrush: grain crushing with rigid Voronoi cells, cohesive bonds and contact dynamics in JAX."""

from ._domain import Box, Polytope, Prism
from ._seeds import random_seeds
from ._tessellation import Tessellation, tessellate, tessellate_cylinder

__version__ = "0.1.0"

__all__ = [
    "Box",
    "Polytope",
    "Prism",
    "Tessellation",
    "random_seeds",
    "tessellate",
    "tessellate_cylinder",
]
