"""Scene presets: wall placement, refusal of impossible scenes, and the static balance of a
three-contact test before the first break."""

import dataclasses
import math

import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush._scene import DEFAULT_SOLVERS
from jaxcrush.study.config import expand, parse_config
from jaxcrush.model.build import build_model


@pytest.mark.parametrize("alpha", [0.0, math.pi / 6, math.pi / 3, math.radians(80)])
def test_three_contact_walls_touch_the_prism_with_normals_at_the_axis(alpha):
    scene = jc.Scene.three_contacts(alpha)
    assert scene.wall_names == ("top", "right", "left")
    for wall, sign in zip(scene.walls[1:], (1, -1)):
        contact = 0.5 * np.array([sign * math.sin(alpha), -math.cos(alpha), 0.0])
        # The normal points from the contact to the axis.
        np.testing.assert_allclose(wall.normal, -contact / 0.5, atol=1e-15)
        # The wall plane touches the prism (inscribed polygon: within its sagitta).
        h = jc.Prism().support(-np.array(wall.normal))
        assert 0.5 * math.cos(math.pi / 290) - 1e-12 <= h <= 0.5 + 1e-12


@pytest.mark.parametrize("make, match", [
    (lambda: jc.Scene.three_contacts(-0.1), r"alpha must lie in \[0, pi/2\) radians, got -0.1"),
    (lambda: jc.Scene.three_contacts(math.pi / 2), r"alpha must lie in \[0, pi/2\)"),
    (lambda: jc.Scene.three_contacts(float("nan")), "alpha must lie"),
    (lambda: jc.Scene.four_contacts(0.0), r"alpha must lie in \(0, pi/2\).*bottom wall"),
    (lambda: jc.Scene.four_contacts(gap=-1e-3), "gap must be a finite number >= 0"),
    (lambda: jc.Scene.three_contacts(0.5, case="C"), "case must be one of"),
    (lambda: jc.Solver(method="gauss-seidel"), r"solver method must be one of \('jacobi', 'apgd', 'chebyshev'\)"),
    (lambda: jc.Solver(restart="everywhere"), r"solver restart must be one of \('point', 'global'\), got 'everywhere'"),
    (lambda: jc.Solver(method="chebyshev", spectral_radius=1.0), r"spectral_radius must lie in \(0, 1\), got 1.0"),
    (lambda: jc.Solver(method="chebyshev", delay=-1), "delay must be an integer >= 0, got -1"),
    (lambda: jc.Solver(relaxation=2.5), r"relaxation must lie in \(0, 2\), got 2.5"),
    (lambda: jc.Scene.diametral("B", solver={"max_iter": 50}), r"solver must be a Solver \(or None"),
    (lambda: jc.Scene.diametral("A").replace(case="b"), r"case must be one of \('A', 'B'\), got 'b'"),
    (lambda: jc.default_solver("A", "semi"), r"bond_damping must be one of \('explicit', 'implicit'\), got 'semi'"),
    (lambda: jc.Scene.diametral("A", bond_springs="stiff"), r"bond_springs must be one of \('explicit', 'implicit'\), got 'stiff'"),
    (lambda: jc.Scene.diametral("B", bond_springs="implicit", bond_damping="explicit"),
     r"bond_springs='implicit' needs bond_damping='implicit'.*got bond_damping='explicit'"),
    (lambda: jc.Scene.diametral("A", bond_springs="implicit", bond_forces="points"),
     r"bond_springs='implicit' with tangential springs needs bond_forces='energy'.*got bond_forces='points'"),
])
def test_impossible_scenes_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_apgd_warns_above_its_stable_step_only():
    # Nesterov's momentum is stable on the quadratic problem while relaxation < 4/3; Jacobi's
    # bound is 2, and both refuse 2 and above.
    import warnings

    with pytest.warns(RuntimeWarning, match="relaxation 1.5 > 4/3"):
        jc.Solver(max_iter=50, relaxation=1.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jc.Solver(max_iter=50, relaxation=1.3)
        jc.Solver(method="jacobi", relaxation=1.9)


def test_the_default_numerics_follow_the_case():
    # Issue 4's grid (benchmarks/RESULTS.md): case A defaults to implicit dashpots (the
    # fastest setting within 1 % / 2 % of the reference there); case B's frictional network
    # needs more iterations per step, and defaults to implicit dashpots too (issue 26: within the round-off scatter of the
    # explicit scheme on Fmax over eight seeds). Every way of making a scene starts from
    # these, and a configuration's solver_* keys change only the fields they name.
    assert jc.default_bond_damping("A") == jc.default_bond_damping("B") == "implicit"
    # Case A's tangential springs make the "points" forces create energy: the energy form
    # there; case B keeps the paper's wording (benchmarks/RESULTS.md, "Bond forces in case A").
    assert (jc.default_bond_forces("A"), jc.default_bond_forces("B")) == ("energy", "points")
    assert max(jc.default_solver("A", d).max_iter for d in ("explicit", "implicit")) < jc.default_solver("B").max_iter
    # Case A's implicit default takes APGD's longer step (inside its 4/3 bound) and its closing
    # wall points, with which 70 iterations follow APGD 200 at relaxation 1 (benchmarks/
    # RESULTS.md, "The wall points' multiplicity"); another method keeps its own step and every
    # wall point.
    a = jc.default_solver("A")
    assert (a.method, a.max_iter, a.relaxation, a.wall_multiplicity) == ("apgd", 70, 1.3, "closing")
    assert jc.default_solver("A", "explicit").wall_multiplicity == jc.default_solver("B").wall_multiplicity == "all"
    jacobi = jc.default_solver("A", method="jacobi")
    assert (jacobi.relaxation, jacobi.wall_multiplicity) == (jc.Solver(method="jacobi").relaxation, "all") == (1.9, "all")
    assert jc.default_solver("A", relaxation=1.0).relaxation == 1.0
    for case in ("A", "B"):
        damping, expected = jc.default_bond_damping(case), jc.default_solver(case)
        for scene in (jc.Scene.diametral(case), jc.Scene.three_contacts(0.5, case), jc.Scene.four_contacts(case=case),
                      jc.Scene(walls=(), case=case)):
            assert (scene.bond_damping, scene.solver) == (damping, expected)
            assert scene.bond_forces == jc.default_bond_forces(case)
        spec, = expand(parse_config({"scene": {"case": case, "solver_tol": 1e-4}}))
        assert spec.scene.solver == dataclasses.replace(expected, tol=1e-4)
        spec, = expand(parse_config({"scene": {"case": case, "bond_damping": "explicit", "solver_tol": 1e-4}}))
        assert spec.scene.solver == dataclasses.replace(jc.default_solver(case, "explicit"), tol=1e-4)
        spec, = expand(parse_config({"scene": {"case": case, "solver_coefficients": "float32"}}))
        assert spec.scene.solver == dataclasses.replace(expected, coefficients="float32")
        spec, = expand(parse_config({"scene": {"case": case, "solver_method": "jacobi"}}))
        assert spec.scene.solver == jc.Solver(max_iter=expected.max_iter, method="jacobi")
    paper = jc.Scene.diametral("A", bond_damping="explicit")
    assert paper.solver == jc.default_solver("A", "explicit")
    # The energy form takes implicit dashpots too (the rows of its stretch rates).
    assert jc.Scene.diametral("A", bond_forces="energy").bond_damping == "implicit"
    own = jc.Solver(max_iter=30, method="jacobi")
    assert jc.Scene.diametral("B", solver=own).solver == own
    # Defaults follow what they depend on through replace; chosen values stay.
    assert jc.Scene.diametral("A").replace(case="B") == jc.Scene.diametral("B")
    assert jc.Scene.diametral("B").replace(case="A") == jc.Scene.diametral("A")
    assert jc.Scene.diametral("A").replace(bond_damping="explicit") == paper
    assert jc.Scene.diametral("A", solver=own).replace(case="B").solver == own
    assert jc.Scene.diametral("A").replace(case="B", cell_friction=False).cell_friction is False
    assert jc.Scene.diametral("A", bond_forces="points").replace(case="B").bond_forces == "points"
    assert jc.Scene.diametral("B", bond_forces="energy").replace(case="A").bond_forces == "energy"
    assert paper.replace(theta=0.9).solver == paper.solver
    # Implicit springs take their own iteration count (their stiff rows, RESULTS.md), in a
    # scene, through replace and in a configuration.
    for case in ("A", "B"):
        stiff = jc.Scene.diametral(case, bond_springs="implicit")
        assert stiff.solver == jc.default_solver(case, bond_springs="implicit") == jc.Solver(
            **DEFAULT_SOLVERS[(case, "implicit springs")])
        assert jc.Scene.diametral(case).replace(bond_springs="implicit") == stiff
        assert stiff.replace(bond_springs="explicit") == jc.Scene.diametral(case)
        spec, = expand(parse_config({"scene": {"case": case, "bond_springs": "implicit", "solver_tol": 1e-4}}))
        assert spec.scene.solver == jc.Solver(max_iter=stiff.solver.max_iter, tol=1e-4)


def test_three_contacts_balance_forces_before_the_first_break():
    tess = jc.tessellate_cylinder(200, seed=2)
    alpha = math.pi / 3
    scene = jc.Scene.three_contacts(alpha)
    res = jc.simulate(tess, scene, max_displacement=5e-4, progress=False)
    assert res.broken_count.sum() == 0
    late = res.top_displacement > 3e-4  # past the start-up transient
    top, right, left = res.wall_normal_force[late].T
    t_right, t_left = res.wall_tangential_force[late, 1:].T
    # Mirror symmetry of the loading (the tessellation is not symmetric: a few per cent).
    np.testing.assert_allclose(right, left, rtol=0.15)
    # Vertical balance: the top force against the laterals' normal and friction forces;
    # friction acts up along the wall (the grain is pushed down and out), at most mu N.
    # (The tangential record is a magnitude: any out-of-plane part makes "vertical" a
    # slight overestimate.)
    vertical = (right + left) * math.cos(alpha) + (t_right + t_left) * math.sin(alpha)
    np.testing.assert_allclose(vertical, top, rtol=0.02)
    assert np.all(np.maximum(t_right / right, t_left / left) <= jc.Params().mu_walls * (1 + 1e-6))


def test_gaps_in_units_of_zeta0_convert_to_d():
    scene = jc.Scene.four_contacts(math.pi / 4, "A", gap=0.5, gap_unit="zeta0")
    assert scene.gaps_in_zeta0 and not scene.unshifted().gaps_in_zeta0
    assert scene.unshifted() == jc.Scene.four_contacts(math.pi / 4, "A")
    assert scene.with_zeta0(2e-3) == jc.Scene.four_contacts(math.pi / 4, "A", gap=1e-3)
    with pytest.raises(ValueError, match="run it through simulate or simulate_ensemble"):
        build_model(jc.tessellate_cylinder(20, seed=0), scene)
    with pytest.raises(ValueError, match=r"zeta0 must be a finite number > 0 \(units of d\), got -1"):
        scene.with_zeta0(-1.0)
    with pytest.raises(ValueError, match=r"gap_unit must be one of \('d', 'zeta0'\), got 'mm'"):
        jc.Scene.three_contacts(0.5, gap=1.0, gap_unit="mm")
    with pytest.raises(ValueError, match="a moving wall defines zeta0"):
        jc.Wall("top", (0, -1, 0), moving=True, gap=1.0, gap_unit="zeta0")


@pytest.mark.slow
def test_a_shift_in_zeta0_runs_the_unshifted_scene_first():
    """zeta0 is the unshifted run's delta_crit, found by simulate and, once per grain, by
    simulate_ensemble; the shifted laterals carry nothing until the grain reaches them."""
    tess = jc.tessellate_cylinder(24, seed=1)
    control = dict(max_displacement=6e-3, progress=False)
    base = jc.simulate(tess, jc.Scene.four_contacts(), **control)
    assert base.status == "force drop" and math.isnan(base.zeta0)
    shifted = jc.simulate(tess, jc.Scene.four_contacts(gap=0.5, gap_unit="zeta0"), **control)
    assert shifted.zeta0 == base.delta_crit
    assert shifted.scene == jc.Scene.four_contacts(gap=0.5 * base.delta_crit)
    laterals = shifted.wall_normal_force[:, 2:]
    assert np.all(laterals[shifted.top_displacement < 0.2 * base.delta_crit] == 0) and laterals.max() > 0
    members = [jc.Member(tess, jc.Scene.four_contacts(gap=g, gap_unit="zeta0")) for g in (0.5, 1.0)]
    results = jc.simulate_ensemble(members, **control)
    assert [r.zeta0 for r in results] == [base.delta_crit] * 2
    assert results[1].scene.walls[2].gap == base.delta_crit
    assert results[0].fmax == pytest.approx(shifted.fmax, rel=1e-9)


@pytest.mark.parametrize("case, tol", [("A", 1e-9), pytest.param("B", 1e-3, marks=pytest.mark.slow)])
def test_a_mirrored_grain_mirrors_the_lateral_forces(case, tol):
    # The model has no handedness: the grain mirrored in x = 0 gives the lateral forces swapped
    # (so a grain that is its own mirror image gives equal ones): the unequal lateral forces of
    # a Voronoi grain before its first break (claim 9) come from its heterogeneity, through the
    # walls' friction (benchmarks/lateral_balance.py). In case B the
    # unconverged frictional solve amplifies the round-off of the mirrored tessellation.
    from jaxcrush.grain.tessellation import random_seeds, tessellate

    domain = jc.Prism()
    seeds = random_seeds(domain, 40, 3, None)
    scene = jc.Scene.three_contacts(math.pi / 6, case)
    forces = []
    for s in (seeds, seeds * [-1, 1, 1]):
        res = jc.simulate(tessellate(s, domain), scene, max_displacement=1e-4, stop_after_peak=None, progress=False)
        assert res.broken_count.sum() == 0
        f = res.wall_normal_force[:, [res.wall_names.index("right"), res.wall_names.index("left")]]
        forces.append(f[f.shape[0] // 2:])
    scale = forces[0].max()
    assert np.abs(forces[0][:, 0] - forces[0][:, 1]).max() > 0.1 * scale  # the random grain is far from symmetric
    np.testing.assert_allclose(forces[1], forces[0][:, ::-1], rtol=0, atol=tol * scale)
