"""Test configuration: float64 everywhere (per-dtype tolerances live in the tests)."""

import jax

jax.config.update("jax_enable_x64", True)
