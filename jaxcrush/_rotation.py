"""Finite rotations as unit quaternions ``[..., 4] = (w, x, y, z)`` (device side, jnp).

Everything that matters for precision is written as ``R - I`` (never ``R`` then ``- I``):
``(R - I) r = 2 w (e x r) + 2 e x (e x r)`` has no cancellation for small rotations, so a
float32 state keeps the relative precision of the (small) rotation itself.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import _vec as vec

__all__ = ["quat_mul", "quat_exp", "rotate_minus_identity", "rotate", "matrix", "matrix_minus_identity",
           "mean_rotation", "integrate"]


def quat_mul(a, b):
    """Hamilton product ``a * b`` of ``[..., 4]`` quaternions."""
    aw, ae = a[..., :1], a[..., 1:]
    bw, be = b[..., :1], b[..., 1:]
    w = aw * bw - vec.dot(ae, be)[..., None]
    e = aw * be + bw * ae + vec.cross(ae, be)
    return jnp.concatenate([w, e], axis=-1)


def quat_exp(omega, h):
    """The rotation by ``omega [..., 3] * h`` (angle |omega| h about omega) as a quaternion."""
    # A norm with a finite derivative at omega = 0 (the state starts at rest).
    sq = vec.dot(omega, omega)[..., None]
    angle = jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0) * h
    # sin(a/2)/|omega| = (h/2) sinc(a/2), finite and smooth at a = 0 (jnp.sinc(x) = sin(pi x)/(pi x)).
    e = 0.5 * h * jnp.sinc(angle / (2 * jnp.pi)) * omega
    return jnp.concatenate([jnp.cos(0.5 * angle), e], axis=-1)


def integrate(q, omega, h):
    """``exp(omega h) * q``: rotate by the world-frame angular velocity ``omega`` over ``h``,
    renormalised so that round-off does not accumulate in the norm."""
    out = quat_mul(quat_exp(omega, h), q)
    return out / jnp.sqrt(_dot4(out, out))[..., None]


def rotate_minus_identity(q, r):
    """``(R(q) - I) r`` for ``q [..., 4]``, ``r [..., 3]``, without cancellation."""
    w, e = q[..., :1], q[..., 1:]
    c = vec.cross(e, r)
    return 2.0 * (w * c + vec.cross(e, c))


def rotate(q, r):
    """``R(q) r``."""
    return r + rotate_minus_identity(q, r)


def matrix_minus_identity(q):
    """``R(q) - I`` as ``[..., 3, 3]`` matrices: ``2 w [e]x + 2 [e]x^2``."""
    w, e = q[..., 0], q[..., 1:]
    x, y, z = e[..., 0], e[..., 1], e[..., 2]
    zero = jnp.zeros_like(x)
    skew = jnp.stack([
        jnp.stack([zero, -z, y], -1),
        jnp.stack([z, zero, -x], -1),
        jnp.stack([-y, x, zero], -1),
    ], -2)
    return 2.0 * (w[..., None, None] * skew + vec.matmul(skew, skew))


def matrix(q):
    """``R(q)`` as ``[..., 3, 3]`` matrices."""
    return jnp.eye(3, dtype=q.dtype) + matrix_minus_identity(q)


def mean_rotation(qa, qb):
    """The rotation half-way between ``qa`` and ``qb`` (normalised quaternion average, sign
    aligned for the double cover); exact for ``qa == qb``."""
    sign = jnp.where(_dot4(qa, qb) < 0, -1.0, 1.0).astype(qa.dtype)[..., None]
    m = qa + sign * qb
    return m / jnp.sqrt(_dot4(m, m))[..., None]


def _dot4(a, b):
    return a[..., 0] * b[..., 0] + vec.dot(a[..., 1:], b[..., 1:])
