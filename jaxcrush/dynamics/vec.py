"""Small-vector algebra on component tuples, written out component by component.

A vector is a tuple of its 3 components (arrays of one shape, or broadcastable), a
quaternion a tuple of 4 and a 3x3 matrix a tuple of its 3 row vectors; every function also
takes ``[..., 3]`` (``[..., 3, 3]``) arrays and splits them (``parts``, ``rows``), and returns
tuples (``join`` stacks them back). Why tuples:

* XLA on the CPU turns reductions over small axes (``jnp.sum(..., axis=-1)``, ``einsum``,
  batched 3x3 matmuls) into slow generic loops, while component arithmetic fuses into one
  vectorised elementwise kernel, several times faster in the contact loop.
* Reverse mode: the transpose of reading a component of a stacked array is a pad back to
  the full array, and stacking then slicing at every operation made the contact geometry's
  gradient cost many times its value; kept as tuples from the gather of the cells' state to
  the solver's rows, the pads go (benchmarks/RESULTS.md, "Component tuples").
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

__all__ = ["parts", "rows", "join", "each", "at", "add", "sub", "scale", "dot", "cross", "matvec", "matmul",
           "transpose", "sum_axis", "combine", "scatter_add"]


def parts(x) -> tuple:
    """The components of ``x``: a tuple as it is, an array's last axis split."""
    return x if isinstance(x, tuple) else tuple(x[..., i] for i in range(x.shape[-1]))


def rows(m) -> tuple:
    """The rows of a 3x3 matrix as vectors: a tuple as it is, a ``[..., 3, 3]`` array split."""
    return m if isinstance(m, tuple) else tuple(parts(m[..., i, :]) for i in range(m.shape[-2]))


def join(v, axis: int = -1):
    """The array of a vector's components, stacked on ``axis``."""
    return jnp.stack(v, axis=axis)


def each(f, v) -> tuple:
    """``f`` applied to every component (an indexing or a broadcast of each)."""
    return tuple(f(c) for c in parts(v))


def at(v, index) -> tuple:
    """The components of ``v`` gathered at ``index`` (one gather per component: its
    transpose is a scatter-add of that component alone)."""
    return each(lambda c: c[index], v)


def add(*vs) -> tuple:
    """The sum of vectors."""
    total = parts(vs[0])
    for v in vs[1:]:
        total = tuple(a + b for a, b in zip(total, parts(v)))
    return total


def sub(a, b) -> tuple:
    """``a - b``."""
    return tuple(x - y for x, y in zip(parts(a), parts(b)))


def scale(s, v) -> tuple:
    """``s v`` for a scalar field ``s`` broadcasting with the components."""
    return tuple(s * c for c in parts(v))


def dot(a, b):
    """``sum_i a_i b_i``."""
    a, b = parts(a), parts(b)
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b) -> tuple:
    """``a x b``, broadcasting the components."""
    a0, a1, a2 = parts(a)
    b0, b1, b2 = parts(b)
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def matvec(m, v) -> tuple:
    """``m v``."""
    v = parts(v)
    return tuple(dot(row, v) for row in rows(m))


def transpose(m) -> tuple:
    """``m^T``."""
    m = rows(m)
    return tuple(tuple(m[i][j] for i in range(3)) for j in range(3))


def matmul(a, b) -> tuple:
    """``a b``."""
    columns = transpose(b)
    return tuple(tuple(dot(row, col) for col in columns) for row in rows(a))


def sum_axis(x, axis: int):
    """The sum of an array over a small ``axis``, as a chain of additions."""
    axis = axis % x.ndim
    # Static slices: ``jnp.take`` would add a bounds test (a select) to every term.
    terms = [jax.lax.index_in_dim(x, i, axis, keepdims=False) for i in range(x.shape[axis])]
    total = terms[0]
    for term in terms[1:]:
        total = total + term
    return total


def combine(weights, vectors) -> tuple:
    """``sum_m weights[..., m] vectors[m]``: vectors (a tuple of them) weighted by the last
    axis of ``weights``."""
    return add(*(scale(weights[..., m], v) for m, v in enumerate(vectors)))


def _scatter(values, index, n):
    return jnp.zeros((n,) + values.shape[1:], values.dtype).at[index].add(values)


@functools.lru_cache(maxsize=None)
def _member_scatter(n: int):
    """``_scatter`` into ``n`` rows, batched as one scatter of member-offset rows.

    vmapped as it is (members with one shared ``index``), the scatter's batch becomes a window
    dimension, and XLA:CPU first copies the values into a member-minor array: a strided pass
    as costly as the scatter (benchmarks/RESULTS.md, "Cost of a solver iteration"). Offsetting
    each member's rows by ``member * n`` makes it a plain scatter of contiguous values. Linear,
    so its derivatives are the plain scatter of the tangents."""
    @jax.custom_batching.custom_vmap
    def batched(values, index):
        return _scatter(values, index, n)

    @batched.def_vmap
    def rule(size, in_batched, values, index):
        if not in_batched[0]:
            values = jnp.broadcast_to(values, (size,) + values.shape)
        if in_batched[1]:
            return jax.vmap(lambda v, i: _scatter(v, i, n))(values, index), True
        offset = (index[None] + n * jnp.arange(size, dtype=index.dtype)[:, None]).reshape(-1)
        flat = _scatter(values.reshape((-1,) + values.shape[2:]), offset, size * n)
        return flat.reshape((size, n) + values.shape[2:]), True

    @jax.custom_jvp
    def scatter(values, index):
        return batched(values, index)

    @scatter.defjvp
    def jvp(primals, tangents):
        values, index = primals
        return scatter(values, index), _scatter(tangents[0], index, n)

    return scatter


def scatter_add(values, index, n: int):
    """Reduction from interactions to cells: ``out[c]`` = the sum of ``values[i]`` with
    ``index[i] == c``; ``values [m, ...]`` -> ``[n, ...]``."""
    return _member_scatter(n)(values, index)
