"""The public init/step pair: a loop written by a user gives what ``simulate`` gives, and
the step vmaps over parameters."""

import jax
import numpy as np

import jaxcrush as jc

STEPS = 24


def _user_loop(scene, model, params, state, steps=STEPS):
    def body(s, _):
        s, info = jc.step(scene, model, params, s)
        return s, info.wall_impulse

    return jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps))(state)


def test_a_user_scan_over_step_matches_simulate():
    tess = jc.tessellate_cylinder(30, seed=2)
    scene = jc.Scene.three_contacts(np.deg2rad(60), "A")
    model, params, state = jc.init(tess, scene)
    final, impulses = _user_loop(scene, model, params, state)
    every = 4
    result = jc.simulate(tess, scene, max_steps=STEPS, progress=False,
                         record_interval=every * float(params.velocity) * float(model.dt))
    assert result.steps == STEPS and result.record_every == every
    np.testing.assert_allclose(np.asarray(final.displacement), result.displacement, rtol=0, atol=1e-14)
    # The records' wall force is the mean impulse over each record's steps over dt.
    normal = np.einsum("swi,wi->sw", np.asarray(impulses), np.asarray(model.wall_normal)) / float(model.dt)
    np.testing.assert_allclose(normal.reshape(-1, every, normal.shape[1]).mean(axis=1), result.wall_normal_force,
                               rtol=1e-10, atol=1e-14)
    assert result.wall_normal_force.max() > 0


def test_step_vmaps_over_parameters():
    tess = jc.tessellate_cylinder(20, seed=1)
    scene = jc.Scene.diametral("B")
    model, params, state = jc.init(tess, scene)
    many = jax.tree_util.tree_map(lambda x: np.stack([x, x]), params)
    many = many.replace(velocity=np.array([1.0, 2.0]) * params.velocity)
    states = jax.tree_util.tree_map(lambda x: np.stack([x, x]), state)
    batched = jax.vmap(lambda p, s: _user_loop(scene, model, p, s, 10)[0])(many, states)
    for i in range(2):
        single = _user_loop(scene, model, jax.tree_util.tree_map(lambda x: x[i], many), state, 10)[0]
        np.testing.assert_allclose(np.asarray(batched.displacement[i]), np.asarray(single.displacement),
                                   rtol=0, atol=1e-13)
    assert not np.allclose(np.asarray(batched.displacement[0]), np.asarray(batched.displacement[1]))
