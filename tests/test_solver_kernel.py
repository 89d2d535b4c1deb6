"""The fused CPU kernel of the contact solve (``Solver.kernel``, ``dynamics.kernel``) against the
XLA program it replaces: vmapped members, derivatives, whole steps, and what it refuses.

Its iterates against the dense float64 reference: tests/test_solver_reference.py.
"""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush.dynamics import kernel
from jaxcrush.dynamics.scan import run_records
from jaxcrush.dynamics.solver import solve_contacts
from jaxcrush.dynamics.state import initial_state
from jaxcrush.model.prepare import prepare

from test_solver_reference import _posed


def _with(scene, **solver):
    return scene.replace(solver=dataclasses.replace(scene.solver, **solver))


def _solver(scene, model, params, posed, kernel_name, iterations=40):
    sc = _with(scene, max_iter=iterations, tol=0.0, kernel=kernel_name)
    return lambda v_free, start: solve_contacts(model, posed.contacts, params, sc, v_free, posed.w_free,
                                                posed.inv_inertia, start, model.dt)


def _largest_difference(a, b):
    return max(float(np.abs(np.asarray(x) - np.asarray(y)).max()) for x, y in zip(a, b))


def test_vmapped_members_equal_their_single_solves():
    """Members of a vmapped solve (the walls' velocities differ, the tessellation is shared)
    are solved one after the other by one call: each equals its single solve exactly, and the
    XLA program's to round-off."""
    scene, model, params, posed = _posed("B")
    members = jnp.stack([posed.v_free * (1.0 + 0.2 * m) for m in range(3)])
    native = _solver(scene, model, params, posed, "native")
    xla = _solver(scene, model, params, posed, "xla")
    batched = jax.jit(jax.vmap(native, in_axes=(0, None)))(members, posed.start)
    scale = max(float(np.abs(np.asarray(x)).max()) for x in batched[0])
    for m in range(3):
        single = jax.jit(native)(members[m], posed.start)
        for got, want in zip(batched[0], single[0]):
            np.testing.assert_array_equal(np.asarray(got[m]), np.asarray(want))
        assert _largest_difference(single[0], jax.jit(xla)(members[m], posed.start)[0]) < 1e-12 * scale


def test_derivatives_pass_through_the_xla_iterations():
    """Forward and reverse mode through a solve with the kernel equal the XLA program's."""
    scene, model, params, posed = _posed("A")
    tangent = jnp.full_like(posed.v_free, 1e-3)
    out = {}
    for name in ("native", "xla"):
        f = _solver(scene, model, params, posed, name)
        primal, dual = jax.jit(lambda v: jax.jvp(lambda x: f(x, posed.start)[0], (v,), (tangent,)))(posed.v_free)
        grad = jax.jit(jax.grad(lambda v: jnp.sum(f(v, posed.start)[0][1])))(posed.v_free)
        out[name] = (primal, dual, grad)
    scale = float(np.abs(np.asarray(out["xla"][2])).max())
    assert scale > 0
    np.testing.assert_allclose(out["native"][2], out["xla"][2], rtol=0, atol=1e-10 * scale)
    for j in (0, 1):
        size = max(float(np.abs(np.asarray(x)).max()) for x in out["xla"][j])
        assert _largest_difference(out["native"][j], out["xla"][j]) <= 1e-10 * size


@pytest.mark.parametrize("case", ["A", "B"])
def test_steps_with_the_kernel_follow_the_xla_steps(case):
    """Sixty loading steps (bonds break, contacts open and close) with either kernel: the same
    states to round-off."""
    tess = jc.tessellate_cylinder(30, seed=3)
    states = {}
    for name in ("native", "xla"):
        scene = jc.Scene.three_contacts(np.deg2rad(60.0), case)
        scene = _with(scene, max_iter=60, kernel=name)
        model, params, _ = prepare(tess, scene)
        states[name], records = run_records(scene, model, params, initial_state(model, scene), 1, 60)
    for field in ("displacement", "velocity", "wall_impulse"):
        want = np.asarray(getattr(states["xla"], field))
        got = np.asarray(getattr(states["native"], field))
        assert np.abs(want).max() > 0
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max(), err_msg=field)


@pytest.mark.parametrize("change, named", [
    ({"method": "chebyshev"}, "'chebyshev'"),
    ({"restart": "global"}, "'global'"),
    ({"tol": 1e-6}, "1e-06"),
])
def test_native_refuses_what_it_does_not_run_before_any_work(change, named):
    tess = jc.tessellate_cylinder(30, seed=3)
    scene = _with(jc.Scene.three_contacts(np.deg2rad(60.0), "B"), kernel="native", **change)
    with pytest.raises(ValueError, match=f"kernel='native'.*{named}"):
        prepare(tess, scene)
    # "auto" runs such a scene as the XLA program, without a word.
    assert kernel.unsupported(_with(scene, kernel="auto")) is not None


def test_native_refuses_float32_and_every_vertex():
    tess = jc.tessellate_cylinder(30, seed=3)
    for scene, named in ((jc.Scene.three_contacts(0.5, "A", dtype="float32"), "float32"),
                         (jc.Scene.three_contacts(0.5, "A", points_per_face=0), "points_per_face 0")):
        with pytest.raises(ValueError, match=named):
            prepare(tess, _with(scene, kernel="native"))


def test_unknown_kernel_is_refused_by_name():
    with pytest.raises(ValueError, match=r"kernel must be one of \('auto', 'native', 'xla'\), got 'gpu'"):
        jc.Solver(kernel="gpu")


def test_without_a_compiler_native_fails_clearly_and_auto_warns(monkeypatch):
    scene, model, params, posed = _posed("B")
    monkeypatch.setenv("CXX", os.path.join(os.sep, "nonexistent", "c++"))
    kernel._target.cache_clear()
    try:
        ok, why = kernel.available(scene, posed.contacts)
        assert not ok and "no C++ compiler" in why and "nonexistent" in why
        with pytest.raises(kernel.KernelUnavailable, match="no C\\+\\+ compiler"):
            jax.jit(_solver(scene, model, params, posed, "native"))(posed.v_free, posed.start)
        with pytest.warns(RuntimeWarning, match="runs as the XLA program"):
            got = jax.jit(_solver(scene, model, params, posed, "auto"))(posed.v_free, posed.start)
        want = jax.jit(_solver(scene, model, params, posed, "xla"))(posed.v_free, posed.start)
        assert _largest_difference(got[0], want[0]) == 0.0
    finally:
        monkeypatch.undo()
        kernel._target.cache_clear()
