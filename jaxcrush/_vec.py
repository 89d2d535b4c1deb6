"""Small-vector algebra on ``[..., 3]`` arrays, written out component by component.

XLA on the CPU turns reductions over small axes (``jnp.sum(..., axis=-1)``, ``einsum``,
batched 3x3 matmuls) into slow generic loops, while explicit component arithmetic fuses into
one vectorised elementwise kernel: 5-15x faster in the contact loop (benchmarks/RESULTS.md).
Device code in the time step uses these helpers instead.
"""

from __future__ import annotations

import jax.numpy as jnp


def dot(a, b):
    """``sum_i a_i b_i`` over the last axis (size 3)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def cross(a, b):
    """``a x b`` over the last axis (size 3), broadcasting the leading axes."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return jnp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def matvec(m, v):
    """``m v`` for ``m [..., 3, 3]``, ``v [..., 3]``."""
    return jnp.stack([dot(m[..., i, :], v) for i in range(3)], axis=-1)


def matmul(a, b):
    """``a b`` for ``[..., 3, 3]`` matrices."""
    return jnp.stack([jnp.stack([dot(a[..., i, :], b[..., :, j]) for j in range(3)], axis=-1)
                      for i in range(3)], axis=-2)


def transpose(a):
    """``a^T`` for ``[..., 3, 3]``."""
    return jnp.swapaxes(a, -1, -2)


def sum_axis(x, axis: int):
    """The sum over a small ``axis``, as a chain of additions."""
    axis = axis % x.ndim
    parts = [jnp.take(x, i, axis=axis) for i in range(x.shape[axis])]
    total = parts[0]
    for part in parts[1:]:
        total = total + part
    return total


def combine(weights, vectors):
    """``sum_m weights[..., m] vectors[..., m, :]``: rows of a frame weighted by components."""
    return sum_axis(weights[..., None] * vectors, axis=-2)
