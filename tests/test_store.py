"""The HDF5 store and checkpoints: round trip, atomic writes under failures and SIGKILL,
clear errors for foreign or corrupt files, a killed run resumed to the uninterrupted result."""

import pathlib
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush.io import store as _store
from jaxcrush.io.store import FORMAT_VERSION, read_store, write_members

WORKER = pathlib.Path(__file__).with_name("_store_worker.py")
sys.path.insert(0, str(WORKER.parent))
from _store_worker import small_run  # noqa: E402


@pytest.fixture(scope="module")
def stored():
    tess, res = small_run()
    return tess, res, jc.Member(tess, jc.Scene.diametral("A"), label={"seed": 3, "alpha": 0.0})


def test_round_trip(tmp_path, stored):
    tess, res, member = stored
    path = tmp_path / "r.h5"
    write_members(path, [("a", member, res)], config={"cells": 40})
    write_members(path, [("b", member, res)])
    attrs, members = read_store(path)
    assert attrs["config"] == {"cells": 40} and attrs["jaxcrush_version"] == jc.__version__
    assert sorted(members) == ["a", "b"]
    m = members["a"]
    assert m.label == {"seed": 3, "alpha": 0.0} and m.scene == res.scene and m.params == res.params
    assert m.wall_names == res.wall_names and m.scalars["fmax"] == res.fmax and m.scalars["status"] == res.status
    for key, value in m.series.items():
        np.testing.assert_array_equal(value, getattr(res, key))
    np.testing.assert_array_equal(m.final["bond_break_step"], res.bond_break_step)
    np.testing.assert_array_equal(m.final["rotation"], res.rotation)
    np.testing.assert_allclose(m.tessellation().volume, tess.volume, rtol=1e-12)
    assert m.fragment_mass.sum() == pytest.approx(1.0)
    np.testing.assert_array_equal(m.part_label, jc.parts(tess, res.bond_break_step < 0).label)
    assert attrs["format_version"] == FORMAT_VERSION and attrs["units"]["force"] == "k* d^2"
    bonds = m.bonds
    assert bonds["cells"].shape == (len(res.bond_break_step), 2)
    # An h5py user places bond i in space: its face centroid lies on the plane between the
    # two seeds (a Voronoi face), normal along the seeds' difference, area positive.
    p, q = tess.seeds[bonds["cells"][:, 0]], tess.seeds[bonds["cells"][:, 1]]
    along = q - p
    np.testing.assert_allclose(np.cross(bonds["normal"], along), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,ij->i", bonds["centroid"] - (p + q) / 2, along), 0.0, atol=1e-9)
    assert np.all(bonds["area"] > 0)
    with h5py.File(path, "r") as f:
        g = f["members/a"]
        assert g["bonds/area"].attrs["units"] == "d^2" and g["series/wall_normal_force"].attrs["units"] == "k* d^2"
        assert all("units" in g["series"][k].attrs for k in g["series"])


def test_version_1_stores_are_read_and_upgraded(tmp_path, stored):
    _, res, member = stored
    path = tmp_path / "r.h5"
    write_members(path, [("a", member, res)])
    new = read_store(path)[1]["a"].bonds
    with h5py.File(path, "a") as f:  # what a version-1 writer left
        del f["members/a/bonds"]
        del f.attrs["units"]
        f.attrs["format_version"] = 1
    attrs, members = read_store(path)
    assert attrs["format_version"] == 1
    for k, v in new.items():
        np.testing.assert_array_equal(members["a"].bonds[k], v)
    write_members(path, [("b", member, res)])
    with h5py.File(path, "r") as f:
        assert f.attrs["format_version"] == FORMAT_VERSION and "bonds" in f["members/a"]
    for key in ("a", "b"):
        np.testing.assert_array_equal(read_store(path)[1][key].bonds["centroid"], new["centroid"])


def test_failing_write_keeps_the_file(tmp_path, stored, monkeypatch):
    _, res, member = stored
    path = tmp_path / "r.h5"
    write_members(path, [("a", member, res)])
    before = path.read_bytes()
    calls = []

    def failing(g, m, r):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("disk full")
        return original(g, m, r)

    original = _store._write_member
    monkeypatch.setattr(_store, "_write_member", failing)
    with pytest.raises(RuntimeError, match="disk full"):
        write_members(path, [("b", member, res), ("c", member, res)])
    assert path.read_bytes() == before and list(tmp_path.iterdir()) == [path]
    with pytest.raises(ValueError, match="member 'a' is already stored"):
        write_members(path, [("a", member, res)])
    assert sorted(read_store(path)[1]) == ["a"]


def test_sigkill_never_leaves_a_half_written_member(tmp_path):
    path = tmp_path / "r.h5"
    proc = subprocess.Popen([sys.executable, str(WORKER), "writer", str(path)])
    try:
        deadline = time.time() + 300
        while time.time() < deadline and (not path.exists() or len(read_store(path, members=False)[1]) < 5):
            time.sleep(0.05)
        time.sleep(0.137)  # mid-write, most likely
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        proc.kill()
    _, members = read_store(path)
    assert len(members) >= 5
    for m in members.values():
        assert len(m.series["time"]) == len(m.series["wall_normal_force"]) > 0
        assert m.final["bond_break_step"].shape == m.final["bond_break_mode"].shape
        assert m.final["displacement"].shape == m.seeds.shape == (40, 3)


def test_foreign_corrupt_and_newer_files_are_refused(tmp_path, stored):
    _, res, member = stored
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = 1
    with pytest.raises(ValueError, match="not a jaxcrush results file"):
        read_store(foreign)
    with pytest.raises(ValueError, match="not a jaxcrush results file"):
        write_members(foreign, [("a", member, res)])
    corrupt = tmp_path / "corrupt.h5"
    good = tmp_path / "good.h5"
    write_members(good, [("a", member, res)])
    data = bytearray(good.read_bytes())
    corrupt.write_bytes(bytes(data[: len(data) // 3]))
    with pytest.raises(ValueError, match="unreadable or corrupt results file"):
        read_store(corrupt)
    with h5py.File(good, "a") as f:
        f.attrs["format_version"] = FORMAT_VERSION + 1
    with pytest.raises(ValueError, match=f"format version {FORMAT_VERSION + 1}.*reads versions 1, {FORMAT_VERSION}"):
        read_store(good)
    with pytest.raises(ValueError, match="no such results file"):
        read_store(tmp_path / "missing.h5")


@pytest.mark.slow
def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path):
    ckpt = tmp_path / "run.ckpt.h5"
    proc = subprocess.Popen([sys.executable, str(WORKER), "run", str(ckpt)])
    try:
        deadline = time.time() + 300
        while time.time() < deadline and not ckpt.exists() and proc.poll() is None:
            time.sleep(0.01)
        # Killed at once: the checkpoint is written atomically, and a later kill lets a fast
        # machine finish the run (whose last checkpoint is its end).
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        proc.kill()
    assert ckpt.exists()
    with h5py.File(ckpt) as f:
        saved_step = int(f["state/step"][()])
    _, whole = small_run()
    assert 0 < saved_step < whole.steps
    _, resumed = small_run(checkpoint=ckpt, checkpoint_every=1)
    assert resumed.steps == whole.steps and resumed.status == whole.status
    np.testing.assert_array_equal(resumed.wall_normal_force, whole.wall_normal_force)
    np.testing.assert_array_equal(resumed.displacement, whole.displacement)
    np.testing.assert_array_equal(resumed.bond_break_step, whole.bond_break_step)
    # A checkpoint is refused for another run.
    tess = jc.tessellate_cylinder(40, seed=4)
    with pytest.raises(ValueError, match="belongs to another run"):
        jc.simulate(tess, jc.Scene.diametral("A"), checkpoint=ckpt, progress=False)


@pytest.mark.slow
def test_shifted_scene_checkpoints_both_runs_and_a_finished_one_replays(tmp_path):
    # Gaps in units of zeta0: the unshifted run that defines zeta0 gets its own checkpoint
    # beside the main one, and both are saved at the end, so rerunning steps nothing.
    tess = jc.tessellate_cylinder(24, seed=1)
    scene = jc.Scene.three_contacts(0.5, "A", gap=0.5, gap_unit="zeta0")
    run = dict(max_displacement=6e-3, stop_after_peak=0.5, records_per_chunk=4, progress=False)
    ckpt = tmp_path / "run.h5"
    first = jc.simulate(tess, scene, checkpoint=ckpt, checkpoint_every=1000, **run)
    unshifted = jc.simulate(tess, scene.unshifted(), **run)
    assert first.zeta0 == unshifted.delta_crit
    with h5py.File(tmp_path / "run.unshifted.h5") as f:
        assert int(f["state/step"][()]) == unshifted.steps
    with h5py.File(ckpt) as f:
        assert int(f["state/step"][()]) == first.steps
    again = jc.simulate(tess, scene, checkpoint=ckpt, checkpoint_every=1000, **run)
    assert again.zeta0 == first.zeta0 and again.steps == first.steps and again.status == first.status
    np.testing.assert_array_equal(again.wall_normal_force, first.wall_normal_force)
    np.testing.assert_array_equal(again.bond_break_step, first.bond_break_step)
