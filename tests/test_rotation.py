import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from jaxcrush.dynamics import rotation as rot


def vector(v):
    """A component tuple as an array ``[..., k]``."""
    return np.stack(v, axis=-1)


def matrix(m):
    """A tuple of rows as an array ``[..., 3, 3]``."""
    return np.stack([vector(row) for row in m], axis=-2)


def random_quats(n, seed=0, scale=1.0):
    r = Rotation.from_rotvec(scale * np.random.default_rng(seed).normal(size=(n, 3)))
    xyzw = r.as_quat()
    return np.c_[xyzw[:, 3], xyzw[:, :3]], r


def test_matrix_and_rotate_agree_with_scipy():
    q, r = random_quats(50)
    v = np.random.default_rng(1).normal(size=(50, 3))
    np.testing.assert_allclose(matrix(rot.matrix(jnp.asarray(q))), r.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(vector(rot.rotate(jnp.asarray(q), jnp.asarray(v))), r.apply(v), atol=1e-14)


def test_exp_and_integrate_are_exact_rotations():
    w = np.random.default_rng(2).normal(size=(20, 3))
    h = 0.37
    q = rot.quat_exp(jnp.asarray(w), h)
    expect = Rotation.from_rotvec(w * h).as_matrix()
    np.testing.assert_allclose(matrix(rot.matrix(q)), expect, atol=1e-14)
    q0, r0 = random_quats(20, seed=3)
    q1 = rot.integrate(jnp.asarray(q0), jnp.asarray(w), h)
    np.testing.assert_allclose(matrix(rot.matrix(q1)), (Rotation.from_rotvec(w * h) * r0).as_matrix(), atol=1e-13)


def test_minus_identity_keeps_float32_precision_for_small_rotations():
    # (R - I) r for a 1e-6 rad rotation: computed via R then - I in float32 it is noise.
    w = np.array([[1e-6, -2e-6, 3e-6]])
    r = np.array([[0.01, 0.02, -0.015]])
    exact = Rotation.from_rotvec(w[0]).apply(r[0]) - r[0]
    q = rot.quat_exp(jnp.asarray(w, jnp.float32), 1.0)
    got = rot.rotate_minus_identity(q, jnp.asarray(r, jnp.float32))
    np.testing.assert_allclose(vector(got)[0].astype(float), exact, rtol=1e-5)


def test_mean_rotation_of_equal_rotations_is_exact_and_sign_safe():
    q, _ = random_quats(10, seed=4)
    m = rot.mean_rotation(jnp.asarray(q), jnp.asarray(-q))  # the same rotations, other cover
    np.testing.assert_allclose(np.abs(np.sum(vector(m) * q, axis=1)), 1.0, atol=1e-14)


def test_exp_is_differentiable_at_rest():
    g = jax.jacfwd(lambda w: jnp.stack(rot.quat_exp(w, 0.1)))(jnp.zeros(3))
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g[1:], 0.05 * np.eye(3), atol=1e-15)
