"""Test configuration: float64 everywhere (per-dtype tolerances live in the tests), and one
persistent XLA compilation cache shared by the tests, their xdist workers and the worker
processes they start (many tests compile the same step programs; the cached executable is the
same program, keyed by its HLO, the compile options and the JAX version)."""

import os
import pathlib
import tempfile

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      str(pathlib.Path(tempfile.gettempdir()) / f"jaxcrush-tests-xla-cache-{os.getuid()}"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

import jax  # noqa: E402  (after the cache's environment, which the worker processes inherit)

jax.config.update("jax_enable_x64", True)
