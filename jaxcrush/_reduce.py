"""Reductions from interactions to cells (device side)."""

from __future__ import annotations

import jax.numpy as jnp


def scatter_add(values, index, n: int):
    """``out[c] = sum of values[i] with index[i] == c``: ``values [m, ...]`` -> ``[n, ...]``."""
    return jnp.zeros((n,) + values.shape[1:], values.dtype).at[index].add(values)
