"""Finite rotations as unit quaternions ``(w, x, y, z)`` (device side, jnp): component tuples
(``dynamics.vec``), or ``[..., 4]`` arrays, which every function splits.

Everything that matters for precision is written as ``R - I`` (never ``R`` then ``- I``):
``(R - I) r = 2 w (e x r) + 2 e x (e x r)`` has no cancellation for small rotations, so a
float32 state keeps the relative precision of the (small) rotation itself.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import vec

__all__ = ["quat_mul", "quat_exp", "rotate_minus_identity", "rotate", "matrix", "matrix_minus_identity",
           "mean_rotation", "mean_rotation_rate", "rate_adjoint", "integrate"]


def quat_mul(a, b) -> tuple:
    """Hamilton product ``a * b`` of quaternions."""
    a, b = vec.parts(a), vec.parts(b)
    aw, ae = a[0], a[1:]
    bw, be = b[0], b[1:]
    w = aw * bw - vec.dot(ae, be)
    return (w,) + vec.add(vec.scale(aw, be), vec.scale(bw, ae), vec.cross(ae, be))


def quat_exp(omega, h) -> tuple:
    """The rotation by ``omega * h`` (angle |omega| h about omega) as a quaternion."""
    # A norm with a finite derivative at omega = 0 (the state starts at rest).
    sq = vec.dot(omega, omega)
    angle = jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0) * h
    # sin(a/2)/|omega| = (h/2) sinc(a/2), finite and smooth at a = 0 (jnp.sinc(x) = sin(pi x)/(pi x)).
    e = vec.scale(0.5 * h * jnp.sinc(angle / (2 * jnp.pi)), omega)
    return (jnp.cos(0.5 * angle),) + e


def integrate(q, omega, h):
    """``[..., 4]`` ``exp(omega h) * q``: rotate ``q [..., 4]`` by the world-frame angular
    velocity ``omega [..., 3]`` over ``h``, renormalised so that round-off does not accumulate
    in the norm (an array in, an array out: the state's rotation)."""
    out = quat_mul(quat_exp(omega, h), q)
    norm = jnp.sqrt(_dot4(out, out))
    return vec.join(tuple(c / norm for c in out))


def rotate_minus_identity(q, r) -> tuple:
    """``(R(q) - I) r``, without cancellation."""
    q = vec.parts(q)
    w, e = q[0], q[1:]
    c = vec.cross(e, r)
    return vec.scale(2.0, vec.add(vec.scale(w, c), vec.cross(e, c)))


def rotate(q, r) -> tuple:
    """``R(q) r``."""
    return vec.add(r, rotate_minus_identity(q, r))


def matrix_minus_identity(q) -> tuple:
    """``R(q) - I`` (rows): ``2 w [e]x + 2 [e]x^2``."""
    w, x, y, z = vec.parts(q)
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return ((-2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)),
            (2.0 * (xy + wz), -2.0 * (xx + zz), 2.0 * (yz - wx)),
            (2.0 * (xz - wy), 2.0 * (yz + wx), -2.0 * (xx + yy)))


def matrix(q) -> tuple:
    """``R(q)`` (rows)."""
    m = matrix_minus_identity(q)
    return tuple(tuple(m[i][j] + (1.0 if i == j else 0.0) for j in range(3)) for i in range(3))


def mean_rotation(qa, qb) -> tuple:
    """The rotation half-way between ``qa`` and ``qb`` (normalised quaternion average, sign
    aligned for the double cover); exact for ``qa == qb``."""
    m, _ = _aligned_sum(qa, qb)
    norm = jnp.sqrt(_dot4(m, m))
    return tuple(c / norm for c in m)


def mean_rotation_rate(qa, qb) -> tuple:
    """The mean rotation's angular velocity in those of ``qa`` and ``qb`` (all world frame):
    ``omega_mid = A omega_a + B omega_b`` exactly, with ``A = c_a0 I - [c_a]x`` for the
    returned quaternions ``(c_a, c_b)`` (``c_a + c_b = 1``; ``1/2`` each for ``qa == qb``).

    From ``q_mid = s / |s|``, ``s = qa +- qb`` and ``dq/dt = (0, omega) q / 2``:
    ``omega_mid = 2 vec(ds/dt s*) / |s|^2``, so ``c_a = qa s* / |s|^2``, ``c_b = +-qb s* / |s|^2``.
    """
    s, sign = _aligned_sum(qa, qb)
    conj = tuple(c / _dot4(s, s) for c in (s[0], -s[1], -s[2], -s[3]))
    return quat_mul(qa, conj), tuple(sign * c for c in quat_mul(qb, conj))


def rate_adjoint(c, m) -> tuple:
    """``A^T m = c_0 m + c x m`` for a weight ``c`` of ``mean_rotation_rate``: the vector whose
    dot with ``omega_a`` is ``(A omega_a) . m``."""
    c = vec.parts(c)
    return vec.add(vec.scale(c[0], m), vec.cross(c[1:], m))


def _aligned_sum(qa, qb):
    """``(qa + sign qb, sign)``, the sign aligning the two for the double cover."""
    qa, qb = vec.parts(qa), vec.parts(qb)
    sign = jnp.where(_dot4(qa, qb) < 0, -1.0, 1.0).astype(qa[0].dtype)
    return tuple(a + sign * b for a, b in zip(qa, qb)), sign


def _dot4(a, b):
    a, b = vec.parts(a), vec.parts(b)
    return a[0] * b[0] + vec.dot(a[1:], b[1:])
