"""A result describes one moment: its final fields (break steps and modes, displacements,
rotations, the state), everything written from them and its last record all refer to the
record that stopped the run, with one time convention (step k ends at (k + 1) dt). Checked on
runs that stop on a force drop in the middle of a chunk: a single run and ensemble members."""

import jax.numpy as jnp
import meshio
import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush.cli import _write_crack_series
from jaxcrush.dynamics.scan import kinetic_energy
from jaxcrush.model.prepare import prepare

CHUNK = 9  # records per chunk: the stops below (67 and 56 records) fall inside a chunk
CONTROL = dict(max_displacement=2e-2, stop_after_peak=0.5, records_per_chunk=CHUNK, progress=False)


@pytest.fixture(scope="module")
def tess():
    return jc.tessellate_cylinder(60, seed=7)


def check_one_moment(tess, scene, res, tmp_path):
    assert res.status == "force drop" and len(res.time) % CHUNK != 0  # stopped inside a chunk
    # The final state is the last record's: its step count, time, broken bonds and energy.
    assert res.steps == len(res.time) * res.record_every == int(res.state.step)
    assert res.time[-1] == pytest.approx(res.steps * res.dt, rel=1e-12)
    broken = res.bond_break_step >= 0
    assert np.all(res.bond_break_step < res.steps)
    np.testing.assert_array_equal(res.broken_count[-1], [np.sum(res.bond_break_mode == m) for m in range(3)])
    assert res.broken_count[-1].sum() == broken.sum() > 0
    model, _, _ = prepare(tess, scene, res.params, dt=res.dt, force_dt=True)
    state = res.state.replace(**{f: jnp.asarray(getattr(res.state, f)) for f in ("velocity", "angular_velocity",
                                                                                  "rotation")})
    assert float(kinetic_energy(model, state)) == pytest.approx(res.kinetic_energy[-1], rel=1e-12)
    # The crack surface and the exported crack series end at the same moment.
    crack = jc.crack_surface(tess, res.bond_break_step, res.bond_break_mode, res.dt)
    times = np.concatenate(crack.cell_data["break_time"])
    assert len(times) == broken.sum() and times.max() <= res.time[-1] * (1 + 1e-12)
    tmp_path.mkdir(exist_ok=True)
    _write_crack_series(tess, res, tmp_path, "m", 4, "vtu")
    frames = sorted(tmp_path.glob("m_crack_*.vtu"))
    assert np.concatenate(meshio.read(frames[-1]).cell_data["broken"]).sum() == broken.sum()
    # Each exported frame counts what its record counts.
    first = meshio.read(frames[0]).cell_data["broken"]
    assert np.concatenate(first).sum() == res.broken_count[0].sum()


def test_a_run_describes_the_moment_it_stopped(tess, tmp_path):
    scene = jc.Scene.diametral("A")
    res = jc.simulate(tess, scene, **CONTROL)
    check_one_moment(tess, scene, res, tmp_path)


@pytest.mark.slow
def test_an_ensemble_member_describes_the_moment_it_stopped(tess, tmp_path):
    scenes = [jc.Scene.diametral("A"), jc.Scene.three_contacts(0.5, "A")]
    results = jc.simulate_ensemble([jc.Member(tess, s) for s in scenes], batch_size=2, **CONTROL)
    # The members stop at different records; the one that stops first froze there.
    for i, (scene, res) in enumerate(zip(scenes, results)):
        check_one_moment(tess, scene, res, tmp_path / str(i))
