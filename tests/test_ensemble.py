"""Ensembles: members batched, padded, vmapped and sharded equal their single runs."""

import dataclasses
import json
import os
import pathlib
import socket
import subprocess
import sys
import types

import jax
import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush.run.ensemble import _groups, batch_key
from jaxcrush.run.pool import WorkerPool

WORKER = pathlib.Path(__file__).with_name("_ensemble_worker.py")
sys.path.insert(0, str(WORKER.parent))
from _ensemble_worker import CONTROL, max_difference, members, pool_work  # noqa: E402


@pytest.mark.slow
def test_members_equal_their_single_runs():
    # Three tessellations of different sizes (padded to common capacities) and three
    # contact angles (one program: the walls live in the model), vmapped together.
    ms = members(3)
    results = jc.simulate_ensemble(ms, batch_size=3, **CONTROL)
    assert len({batch_key(m.scene) for m in ms}) == 1
    assert len({r.dt for r in results}) == 1 and all(r.steps >= 100 for r in results)
    # XLA compiles the batched, padded program differently from the single one (fusion,
    # multiply-add contraction): the solver's impulses differ in the last bit from the first
    # iteration, and the redundant rigid contact network amplifies that: 0.3-5e-12 after
    # 100 steps here, ~1e-5 on Fmax after 2000 (benchmarks/RESULTS.md, ensembles).
    assert max_difference(results, ms) < 1e-11


@pytest.mark.slow
def test_members_of_the_regular_model_equal_their_single_runs_to_1e_12():
    # With compliant contacts and Jacobi the dynamics does not amplify round-off (see
    # jaxcrush/run/gradients.py): the same members, padded and vmapped, equal their single runs
    # to 3e-14 after 100 steps, 1.0e-12 after 1050 (rigid contacts: 0.3-5e-12 after 100).
    ms = [dataclasses.replace(m, scene=m.scene.replace(contact_stiffness=100.0, solver=jc.Solver(method="jacobi",
                                                                                               max_iter=30)))
          for m in members(3)]
    results = jc.simulate_ensemble(ms, batch_size=3, **CONTROL)
    assert max_difference(results, ms) < 1e-12


@pytest.mark.slow
def test_sharded_over_two_host_devices_equals_single_runs():
    out = subprocess.run([sys.executable, str(WORKER), "2", "2"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["devices"] == 2 and report["statuses"] == ["max steps"] * 3
    assert report["difference"] < 1e-11


@pytest.mark.slow
def test_two_processes_on_localhost_equal_single_runs():
    # jax.distributed with the coordinator on 127.0.0.1: one CPU device per process, the
    # member axis sharded over both, every process builds every member and gets every result.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    procs = [subprocess.Popen([sys.executable, str(WORKER), "1", "2", str(i), str(port)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in (0, 1)]
    outs = [p.communicate(timeout=900) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
    report = json.loads(outs[0][0].strip().splitlines()[-1])
    assert report["processes"] == 2 and report["devices"] == 2
    assert report["statuses"] == ["max steps"] * 3 and report["difference"] < 1e-11


@pytest.mark.slow
def test_worker_processes_equal_the_in_process_run():
    # Two spawned workers, each pinned to a core, take the batches as they become free; the
    # same programs (capacities, time step, batch length) as in this process.
    ms = members(3)
    seen = []
    pooled = jc.simulate_ensemble(ms, batch_size=1, processes=2, on_result=lambda i, r: seen.append(i), **CONTROL)
    local = jc.simulate_ensemble(ms, batch_size=1, **CONTROL)
    assert sorted(seen) == [0, 1, 2]
    for a, b in zip(pooled, local):
        assert a.dt == b.dt and a.steps == b.steps and a.status == b.status
        for x, y in ((a.wall_normal_force, b.wall_normal_force), (a.displacement, b.displacement)):
            assert np.max(np.abs(x - y)) <= 1e-12 * np.max(np.abs(y))


def test_worker_failures_stop_the_pool_with_a_clear_error():
    with WorkerPool(2) as pool:
        assert sorted(pool.imap(pool_work, [2, 0, 3])) == [(0, 0), (0, 1), (2, 0), (2, 1), (2, 2)]
    # A worker is pinned to its core from its start and keeps its cache between tasks and
    # between imap calls; the parent keeps every core.
    cores = sorted(os.sched_getaffinity(0))
    with WorkerPool(1) as pool:
        assert list(pool.imap(pool_work, [-3, -3])) == [(0, ([cores[0]], 1)), (1, ([cores[0]], 2))]
        assert list(pool.imap(pool_work, [-3])) == [(0, ([cores[0]], 3))]
        with pytest.raises(RuntimeError, match="failed on task 1:(.|\n)*ArithmeticError: task -1 fails"):
            list(pool.imap(pool_work, [1, -1]))
        assert pool.workers == []  # stopped
    assert sorted(os.sched_getaffinity(0)) == cores
    got = []
    with pytest.raises(RuntimeError, match=r"jaxcrush-worker-0 \(pid \d+\) died with exit code 3"):
        with WorkerPool(1) as pool:
            for item in pool.imap(pool_work, [2, -2, 5]):
                got.append(item)
    assert got == [(0, 0), (0, 1)]  # what came back before the loss is kept


def test_results_come_back_in_order_and_as_they_finish():
    ms = members(2)
    seen = []
    results = jc.simulate_ensemble(ms, batch_size=1, on_result=lambda i, r: seen.append((i, r.fmax)), **CONTROL)
    assert sorted(seen) == [(0, results[0].fmax), (1, results[1].fmax)]
    # One program for the group: batches of one share the time step and the compilation.
    assert results[0].dt == results[1].dt and results[0].compile_time == results[1].compile_time > 0


def test_the_workers_take_the_longest_batches_first(monkeypatch):
    # Sizes 30 and 80 run as two programs (size classes); the larger one has more contact
    # points and a smaller time step, so the pool gets it first whatever the members' order.
    given = []
    imap = WorkerPool.imap

    def recording(self, work, tasks):
        given.extend(max(m.tessellation.n_cells for m in task.members) for task in tasks)
        return imap(self, work, tasks)

    monkeypatch.setattr(WorkerPool, "imap", recording)
    ms = [jc.Member(jc.tessellate_cylinder(n, seed=0), jc.Scene.diametral("A")) for n in (30, 80)]
    results = jc.simulate_ensemble(ms, batch_size=1, processes=2, **CONTROL)
    assert given == [80, 30]
    assert results[0].dt > results[1].dt  # results stay in the members' order


def test_skipped_members_keep_the_others_as_they_would_have_run():
    # The members of members(3) have different sizes, hence different stability limits; the
    # group's time step is the smallest. Skipping members (what an interrupted study resumes
    # with) leaves the others' time step, program and results as in the whole ensemble.
    ms = members(3)
    whole = jc.simulate_ensemble(ms, batch_size=2, **CONTROL)
    seen = []
    part = jc.simulate_ensemble(ms, batch_size=2, skip=[0, 2], on_result=lambda i, r: seen.append(i), **CONTROL)
    assert seen == [1] and part[0] is None and part[2] is None
    assert part[1].dt == whole[1].dt
    assert part[1].fmax == whole[1].fmax and np.array_equal(part[1].wall_normal_force, whole[1].wall_normal_force)
    with pytest.raises(ValueError, match=r"skip must hold member indices in \[0, 3\), got \[3\]"):
        jc.simulate_ensemble(ms, skip=[3], **CONTROL)


@pytest.mark.slow
def test_members_of_very_different_sizes_get_separate_programs():
    # Within 1.5x of a class's smallest grain members share a program (padded); a grain 2x
    # larger would impose its capacities and its smaller time step on the small ones.
    scenes = [jc.Scene.three_contacts(a) for a in (0.2, 0.4)]
    sizes = [400, 50, 70, 100, 60, 200, 150]
    ms = [jc.Member(types.SimpleNamespace(n_cells=n), scenes[i % 2]) for i, n in enumerate(sizes)]
    classes = [[sizes[i] for i in index] for _, index in _groups(ms)]
    assert classes == [[50, 60, 70], [100, 150], [200], [400]]
    assert len({key for key, _ in _groups(ms)}) == 1
    diametral = jc.Member(types.SimpleNamespace(n_cells=60), jc.Scene.diametral())
    assert _groups(ms + [diametral])[-1][1] == [len(ms)]  # another scene: its own program


def test_bad_member_is_refused_before_any_run():
    ms = members(2)
    bad = jc.Member(ms[1].tessellation, ms[1].scene, jc.Params(sigma_n=-1.0), label={"i": 7})
    with pytest.raises(ValueError, match=r"member 1 \(\{'i': 7\}\): Params.sigma_n must be finite and > 0"):
        jc.simulate_ensemble([ms[0], bad], **CONTROL)
    with pytest.raises(ValueError, match="batch_size must be an integer >= 1, got 0"):
        jc.simulate_ensemble(ms, batch_size=0, **CONTROL)
    with pytest.raises(ValueError, match="processes must be an integer >= 1, got 0"):
        jc.simulate_ensemble(ms, processes=0, **CONTROL)
    with pytest.raises(ValueError, match="devices and processes > 1 exclude each other"):
        jc.simulate_ensemble(ms, processes=2, devices=jax.devices(), **CONTROL)


def _same_runs(a, b):
    return all(x.fmax == y.fmax and x.status == y.status and np.array_equal(x.wall_normal_force, y.wall_normal_force)
               and np.array_equal(x.bond_break_step, y.bond_break_step) for x, y in zip(a, b))


def _counting_chunks(monkeypatch):
    """Count the compiled chunks the ensembles run from here on: ``counter["n"]``; a chunk
    numbered ``counter["fail_at"]`` raises instead."""
    import jaxcrush.run.ensemble as ensemble

    counter = {"n": 0, "fail_at": None}
    call = ensemble._Program.__call__

    def counting(self, *args):
        counter["n"] += 1
        if counter["n"] == counter["fail_at"]:
            raise RuntimeError(f"stopped in chunk {counter['n']}")
        return call(self, *args)

    monkeypatch.setattr(ensemble._Program, "__call__", counting)
    return counter


def test_a_stopped_batch_resumes_from_its_checkpoint_as_if_never_stopped(tmp_path, monkeypatch):
    import jaxcrush.run.ensemble as ensemble

    ms = members(2)
    chunks = _counting_chunks(monkeypatch)
    whole = jc.simulate_ensemble(ms, batch_size=2, **CONTROL)
    n_whole = chunks["n"]
    monkeypatch.setattr(ensemble, "BATCH_CHECKPOINT_SECONDS", 0.0)  # a checkpoint after every chunk
    chunks.update(n=0, fail_at=3)
    with pytest.raises(RuntimeError, match="stopped in chunk 3"):
        jc.simulate_ensemble(ms, batch_size=2, checkpoint_dir=tmp_path, **CONTROL)
    (saved,) = tmp_path.iterdir()
    chunks.update(n=0, fail_at=None)
    resumed = jc.simulate_ensemble(ms, batch_size=2, checkpoint_dir=tmp_path, **CONTROL)
    # Bit for bit the uninterrupted runs, after only the chunks the checkpoint did not hold;
    # the batch's file goes once both members are handed on.
    assert _same_runs(resumed, whole)
    assert n_whole > 3 and chunks["n"] == n_whole - 2
    assert not saved.exists() and not any(tmp_path.iterdir())


def test_members_finished_before_a_stop_are_handed_on_from_the_checkpoint(tmp_path, monkeypatch):
    ms = members(2)
    whole = jc.simulate_ensemble(ms, batch_size=2, **CONTROL)

    def lost(i, r):  # the caller fails on the first result: neither is kept
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        jc.simulate_ensemble(ms, batch_size=2, checkpoint_dir=tmp_path, on_result=lost, **CONTROL)
    assert len(list(tmp_path.iterdir())) == 1
    chunks = _counting_chunks(monkeypatch)
    got = []
    again = jc.simulate_ensemble(ms, batch_size=2, checkpoint_dir=tmp_path, on_result=lambda i, r: got.append(i),
                                 **CONTROL)
    assert chunks["n"] == 0 and sorted(got) == [0, 1] and _same_runs(again, whole)
    assert not any(tmp_path.iterdir())
    # A checkpoint is its batch's own: another batch (one of the members alone) starts afresh.
    with pytest.raises(OSError):
        jc.simulate_ensemble(ms, batch_size=2, checkpoint_dir=tmp_path, on_result=lost, **CONTROL)
    alone = jc.simulate_ensemble(ms[:1], batch_size=1, checkpoint_dir=tmp_path, **CONTROL)
    assert chunks["n"] > 0 and alone[0].steps == whole[0].steps and len(list(tmp_path.iterdir())) == 1


def test_a_bad_checkpoint_folder_is_refused_before_any_run(tmp_path):
    ms = members(1)
    with pytest.raises(ValueError, match="checkpoint_dir must be None or a folder path, got 3"):
        jc.simulate_ensemble(ms, checkpoint_dir=3, **CONTROL)
    afile = tmp_path / "f.h5"
    afile.write_bytes(b"x")
    with pytest.raises(ValueError, match="checkpoint_dir must be a folder .* got the file"):
        jc.simulate_ensemble(ms, checkpoint_dir=afile, **CONTROL)
    assert afile.read_bytes() == b"x"
