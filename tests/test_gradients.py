"""The smoothed model and the derivatives of Fmax: forward against reverse mode, ensembles,
central finite differences at N = 200, the scaling identities and the per-bond map."""

import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush.dynamics.bonds import damage_ramp
from jaxcrush.run.gradients import smooth_max

# The smoothed model: damage ramp, compliant cell contacts, projected Jacobi (continuous in
# the parameters; APGD's restarts are switches). Compliant contacts converge fast: 30
# iterations give Fmax within 3 % of 300 at N = 200. Explicit dashpots (the paper's scheme):
# case A's default implicit ones take a 6.6x larger dt, at which these compliant contacts
# give an Fmax 14 % lower (N = 200, README "Derivatives of Fmax").
SMOOTH = dict(bond_breakage="smooth", contact_stiffness=100.0, bond_damping="explicit",
              solver=jc.Solver(method="jacobi", max_iter=30))
PARAMS = jc.Params()
WRT = ("k_n", "k_t", "sigma_n", "sigma_t", "damping", "mu_walls")


def test_damage_ramp_and_smooth_max():
    r = np.array([0.0, 0.9, 0.95, 1.0, 1.05, 1.1, 2.0])
    np.testing.assert_allclose(damage_ramp(r, 0.1), [0, 0, 0, 0.5, 1, 1, 1], atol=1e-15)
    assert float(smooth_max(np.array([1.0, 3.0, 2.0]), 0.01)) == pytest.approx(3.0, rel=1e-12)
    assert float(smooth_max(np.array([3.0, 3.0, 1.0]), 0.01)) == pytest.approx(3.0 + 0.03 * np.log(2), rel=1e-12)


@pytest.fixture(scope="module")
def grain():
    return jc.tessellate_cylinder(40, seed=0)


@pytest.mark.slow
def test_smooth_model_approaches_the_brittle_one(grain):
    brittle = jc.simulate(grain, jc.Scene.diametral("A"), progress=False)
    smooth = jc.Scene.diametral("A", bond_breakage="smooth")
    gaps = [abs(jc.simulate(grain, smooth, jc.Params(break_width=w), progress=False).fmax - brittle.fmax)
            for w in (0.4, 0.02)]
    # A wide ramp softens the bonds well before their strength; a narrow one is brittle.
    assert gaps[0] > 0.05 * brittle.fmax and gaps[1] < 0.5 * gaps[0], gaps


@pytest.mark.slow
def test_forward_reverse_and_ensemble_agree(grain):
    scene = jc.Scene.diametral("A", **SMOOTH)
    other = jc.tessellate_cylinder(32, seed=1)
    wrt = ("k_n", "sigma_n", "mu_walls")
    members = [jc.Member(grain, scene, PARAMS), jc.Member(other, scene, PARAMS.replace(sigma_n=6e-3))]
    fwd = jc.ensemble_fmax_and_grad(members, wrt=wrt, n_records=6)
    rev = jc.ensemble_fmax_and_grad(members, wrt=wrt, mode="reverse", per_bond=("sigma_n",), n_records=6)
    # Each member alone, at the ensemble's time step: the padding and the vmap change nothing.
    alone = [jc.fmax_and_grad(m.tessellation, m.scene, m.params, wrt=wrt, n_records=6, dt=fwd.members[0].dt)
             for m in members]
    for f, r, a, m in zip(fwd.members, rev.members, alone, members):
        assert r.fmax == pytest.approx(f.fmax, rel=1e-12) and a.fmax == pytest.approx(f.fmax, rel=1e-10)
        assert f.fmax_hard <= f.fmax <= f.fmax_hard * (1 + 0.01 * np.log(6))
        for k in wrt:
            assert a.grad[k] == pytest.approx(f.grad[k], rel=1e-8)
            assert np.sum(r.grad[k]) == pytest.approx(f.grad[k], rel=1e-9, abs=1e-14)
        assert r.grad["sigma_n"].shape == (m.tessellation.n_faces,)
    assert fwd.grad["k_n"] == pytest.approx(np.mean([f.grad["k_n"] for f in fwd.members]), rel=1e-12)
    assert fwd.fmax == pytest.approx(np.mean([f.fmax for f in fwd.members]), rel=1e-12)


@pytest.fixture(scope="module")
def grain200():
    return jc.tessellate_cylinder(200, seed=0)


@pytest.fixture(scope="module")
def sensitivity200(grain200):
    """The objective (records to the first force drop), its forward-mode derivatives and a
    reverse-mode per-bond map of the strengths (N = 200, case A)."""
    scene = jc.Scene.diametral("A", **SMOOTH)
    objective = jc.FmaxObjective([jc.Member(grain200, scene, PARAMS)])
    fixed = dict(n_records=objective.n_records, dt=objective.dt)
    fwd = jc.fmax_and_grad(grain200, scene, PARAMS, wrt=WRT, **fixed)
    rev = jc.fmax_and_grad(grain200, scene, PARAMS, wrt=("sigma_n", "sigma_t"), mode="reverse",
                           per_bond=("sigma_n", "sigma_t"), **fixed)
    return objective, fwd, rev


def central_difference(objective, params, name, rel=1e-7):
    # Friction makes the objective only piecewise smooth (stick-slip switches of the wall
    # points): the slope over h = 1e-4 p differs from the local one by 5e-3, over 1e-7 p by
    # 4e-7; round-off is ~1e-8 at this h.
    value = getattr(params, name)
    hi, lo = (objective.at([params.replace(**{name: value * (1 + s)})])[0] for s in (rel, -rel))
    return (hi - lo) / (2 * rel * value)


@pytest.mark.slow
@pytest.mark.xdist_group("gradients200")
@pytest.mark.parametrize("name", WRT)
def test_derivatives_match_central_differences(sensitivity200, name):
    objective, fwd, _ = sensitivity200
    fd = central_difference(objective, PARAMS, name)
    if fd == 0.0:
        # A strength no bond's load reaches the ramp of (97.5 % of it) before the first drop
        # does not act, exactly: then no bond broke in that mode in the window.
        assert name in ("sigma_n", "sigma_t") and fwd.grad[name] == 0.0
        run = objective.runs[0]
        mode = 0 if name == "sigma_n" else (1, 2)
        window = (run.bond_break_step >= 0) & (run.bond_break_step < objective.n_records * objective.record_every)
        assert not np.isin(run.bond_break_mode[window], mode).any()
        return
    # Every other parameter moves Fmax: a zero derivative would pass a relative test trivially.
    assert abs(fd) * getattr(PARAMS, name) > 1e-2 * fwd.fmax, (name, fd)
    assert fwd.grad[name] == pytest.approx(fd, rel=1e-3), name


@pytest.mark.slow
@pytest.mark.xdist_group("gradients200")
def test_friction_between_cells_derivative(grain200):
    """Case B's cell friction on case A's bonds: the first 40 records (the rise of the force)."""
    scene = jc.Scene.diametral("A", cell_friction=True, **SMOOTH)
    params = PARAMS.replace(mu_cells=0.3)
    objective = jc.FmaxObjective([jc.Member(grain200, scene, params)], n_records=40)
    fwd = jc.fmax_and_grad(grain200, scene, params, wrt=("mu_cells",), n_records=40, dt=objective.dt)
    fd = central_difference(objective, params, "mu_cells")
    assert abs(fd) * params.mu_cells > 1e-2 * fwd.fmax, fd
    assert fwd.grad["mu_cells"] == pytest.approx(fd, rel=1e-3)


@pytest.mark.slow
@pytest.mark.xdist_group("gradients200")
def test_per_bond_map_peaks_where_the_crack_starts(grain200, sensitivity200):
    objective, fwd, rev = sensitivity200
    strength_map = PARAMS.sigma_n * rev.grad["sigma_n"] + PARAMS.sigma_t * rev.grad["sigma_t"]
    for k in ("sigma_n", "sigma_t"):
        assert np.sum(rev.grad[k]) == pytest.approx(fwd.grad[k], rel=1e-8, abs=1e-15)
    run = objective.runs[0]
    broken = np.flatnonzero(run.bond_break_step >= 0)
    first = broken[np.argsort(run.bond_break_step[broken], kind="stable")][:10]
    top = np.argsort(strength_map)[::-1][:5]
    # The bonds that control the strength are among the first to break (measured: the five
    # largest entries are the 1st, 2nd, 4th, 6th and 7th bonds to break).
    assert len(set(top) & set(first)) >= 4, (top, first)


@pytest.mark.slow
def test_implicit_solver_derivative(grain):
    """``Solver(derivative="implicit")``: the linearised contact problem at each solve's last
    iterate. Its forward and reverse modes are one linear map and its transpose; against
    central differences of a converged solve (Jacobi 1000) it is exact (measured: within
    1e-4 of the unrolled derivative); with Jacobi 30 it differs from the exact (unrolled)
    derivative by as much as the solve is from converged (measured 5e-5 to 3e-3 here)."""
    # Parameters that act within the 40 records (the rise of the force: with case A's
    # energy-form bonds no bond of this grain reaches its strengths there, so neither
    # strength acts, exactly).
    wrt = ("k_n", "k_t", "mu_walls")

    def scene(iterations, derivative):
        solver = jc.Solver(method="jacobi", max_iter=iterations, derivative=derivative)
        return jc.Scene.diametral("A", **{**SMOOTH, "solver": solver})

    fast = {d: jc.fmax_and_grad(grain, scene(30, d), PARAMS, wrt=wrt, n_records=40) for d in ("unrolled", "implicit")}
    rev = jc.fmax_and_grad(grain, scene(30, "implicit"), PARAMS, wrt=wrt, mode="reverse", n_records=40,
                           dt=fast["implicit"].dt)
    assert fast["implicit"].fmax == pytest.approx(fast["unrolled"].fmax, rel=1e-12)
    for k in wrt:
        assert rev.grad[k] == pytest.approx(fast["implicit"].grad[k], rel=1e-9), k
        assert fast["implicit"].grad[k] == pytest.approx(fast["unrolled"].grad[k], rel=1e-2), k
    # A different derivative indeed (the option reaches the solver).
    assert fast["implicit"].grad["mu_walls"] != pytest.approx(fast["unrolled"].grad["mu_walls"], rel=1e-4)
    converged = scene(1000, "implicit")
    objective = jc.FmaxObjective([jc.Member(grain, converged, PARAMS)], n_records=40)
    s = jc.fmax_and_grad(grain, converged, PARAMS, wrt=wrt, n_records=40, dt=objective.dt)
    for k in wrt:
        fd = central_difference(objective, PARAMS, k)
        assert abs(fd) * getattr(PARAMS, k) > 1e-2 * s.fmax, (k, fd)
        assert s.grad[k] == pytest.approx(fd, rel=5e-4), k


@pytest.mark.slow
def test_scaling_identities():
    """Quasi-statically Fmax is homogeneous of degree 1 in the strengths and of degree 0 in
    the stiffnesses. A box pressed on its faces keeps the model homogeneous (a cylinder's
    wall points close one after the other at their initial gaps, a length that does not
    scale: there the strength elasticities sum to 0.2 at N = 200); what remains is inertia
    at the fixed loading rate and finite rotations: measured 0.959 and 0.023 at N = 100
    (0.970 and 0.007 at N = 200)."""
    box = jc.Box((-0.5, -0.5, -0.25), (0.5, 0.5, 0.25))
    grain = jc.tessellate(jc.random_seeds(box, 100, seed=0, min_distance=0.5 * (0.5 / 100) ** (1 / 3)), box)
    s = jc.fmax_and_grad(grain, jc.Scene.diametral("A", **SMOOTH), PARAMS, wrt=("sigma_n", "sigma_t", "k_n", "k_t"))
    e = {k: getattr(PARAMS, k) * g / s.fmax for k, g in s.grad.items()}
    assert e["sigma_n"] > 0.1 and e["sigma_t"] > 0.1, e
    assert e["sigma_n"] + e["sigma_t"] == pytest.approx(1.0, abs=0.08), e
    assert abs(e["k_n"] + e["k_t"]) < 0.05, e


def test_forward_derivatives_of_a_scene_with_the_fused_kernel():
    # Fast: a scene whose solve the fused kernel runs (kernel "native"; "auto", the default,
    # wherever a compiler is found) gives the XLA program's Fmax and derivatives: the
    # differentiated program solves by the XLA iterations (forward mode's vmap over tangents
    # around the members' vmap once failed to trace with the kernel's batching).
    tiny = jc.tessellate_cylinder(24, seed=1)
    out = {}
    for name in ("native", "xla"):
        scene = jc.Scene.diametral("A", **dict(SMOOTH, solver=jc.Solver(method="jacobi", max_iter=10, kernel=name)))
        out[name] = jc.fmax_and_grad(tiny, scene, PARAMS, wrt=("sigma_n", "k_n"), n_records=2)
    assert out["native"].fmax == out["xla"].fmax > 0
    assert out["native"].grad == out["xla"].grad and any(g != 0 for g in out["xla"].grad.values())


def test_bad_requests_are_refused(grain):
    scene = jc.Scene.diametral("A", **SMOOTH)
    with pytest.raises(ValueError, match="wrt: 'sigma' is not a Params field"):
        jc.fmax_and_grad(grain, scene, wrt=("sigma",), n_records=2)
    with pytest.raises(ValueError, match="per-bond derivatives need mode='reverse'"):
        jc.fmax_and_grad(grain, scene, wrt=("sigma_n",), per_bond=("sigma_n",), n_records=2)
    with pytest.raises(ValueError, match="mode must be 'forward' or 'reverse'"):
        jc.fmax_and_grad(grain, scene, mode="adjoint", n_records=2)
    with pytest.raises(ValueError, match="temperature must be a finite number > 0"):
        jc.fmax_and_grad(grain, scene, temperature=0.0, n_records=2)
    with pytest.raises(ValueError, match="member 1 .*compiles another step"):
        jc.ensemble_fmax_and_grad([jc.Member(grain, scene), jc.Member(grain, jc.Scene.diametral("B", **SMOOTH))],
                                  n_records=2)
    # The warning comes before any work: a bad temperature then stops the call before a run.
    with pytest.warns(UserWarning, match="rigid contacts"), pytest.raises(ValueError, match="temperature"):
        jc.fmax_and_grad(grain, jc.Scene.diametral("A", bond_breakage="smooth"), temperature=-1.0, n_records=2)
    with pytest.raises(ValueError, match="solver derivative must be one of .*got 'adjoint'"):
        jc.Solver(derivative="adjoint")
    with pytest.raises(ValueError, match="bond_breakage must be one of"):
        jc.Scene.diametral("A", bond_breakage="soft")
    with pytest.raises(ValueError, match="Params.break_width must be finite and > 0"):
        jc.simulate(grain, scene, jc.Params(break_width=0.0), progress=False)
