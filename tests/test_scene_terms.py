"""A scene compiles only the terms it uses: measured on the jaxpr of one step."""

import jax
import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush.model.prepare import prepare
from jaxcrush.dynamics.state import initial_state
from jaxcrush.dynamics.step import step


def count_work(jaxpr) -> int:
    """Elements produced by the equations of a jaxpr, including those of the loops and
    branches inside it: a vectorised term (3 bond components instead of 1) counts by size."""
    total = 0
    for eqn in jaxpr.eqns:
        total += sum(int(np.prod(v.aval.shape)) for v in eqn.outvars)
        for value in eqn.params.values():
            inner = getattr(value, "jaxpr", value)  # a ClosedJaxpr wraps its Jaxpr
            if hasattr(inner, "eqns"):
                total += count_work(inner)
    return total


@pytest.fixture(scope="module")
def tess():
    return jc.tessellate_cylinder(40, seed=1)


def step_size(tess, scene, params=None):
    model, params, _ = prepare(tess, scene, params)
    state = initial_state(model, scene)
    closed = jax.make_jaxpr(lambda s: step(scene, model, params, s))(state)
    return count_work(closed.jaxpr), model


def test_case_b_has_no_tangential_bond_terms_and_case_a_no_cell_friction(tess):
    a, _ = step_size(tess, jc.Scene.diametral("A"))
    a_normal_bonds, _ = step_size(tess, jc.Scene.diametral("A", bond_tangential=False), jc.Params(k_t=0.0))
    assert a_normal_bonds < a
    b, _ = step_size(tess, jc.Scene.diametral("B"))
    b_frictionless, _ = step_size(tess, jc.Scene.diametral("B", cell_friction=False), jc.Params.for_case("B", mu_cells=0.0))
    assert b_frictionless < b


def test_wall_friction_and_gravity_only_when_asked(tess):
    with_friction, _ = step_size(tess, jc.Scene.diametral("A"))
    without, _ = step_size(tess, jc.Scene.diametral("A", wall_friction=False), jc.Params(mu_walls=0.0))
    assert without < with_friction
    gravity, _ = step_size(tess, jc.Scene.diametral("A", gravity=(0.0, -1.0, 0.0)))
    assert gravity > with_friction


def test_only_the_listed_walls_exist(tess):
    one_wall = jc.Scene.diametral("A").replace(walls=(jc.Wall("top", (0.0, -1.0, 0.0), moving=True),))
    _, model = step_size(tess, one_wall)
    assert model.wall_normal.shape == (1, 3)
    np.testing.assert_array_equal(np.asarray(model.wall_index), 0)
