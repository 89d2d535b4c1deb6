"""Run a small ensemble and the single runs of its members; print their largest relative
difference (a subprocess of tests/test_ensemble.py).

    python _ensemble_worker.py DEVICES BATCH [PROCESS_ID PORT]

With PROCESS_ID and PORT it is one of two processes of a ``jax.distributed`` run on
localhost; process 0 reports.
"""

import json
import sys

import jax
import numpy as np

import jaxcrush as jc

CONTROL = dict(max_displacement=1e-3, record_interval=1e-5, records_per_chunk=5, max_steps=100, progress=False)


def members(n):
    alphas = [0.0, 0.4, 0.8][:n]
    return [jc.Member(jc.tessellate_cylinder(50 + 10 * i, seed=i), jc.Scene.three_contacts(a), label={"i": i})
            for i, a in enumerate(alphas)]


def max_difference(results, ms):
    worst = 0.0
    for r, m in zip(results, ms):
        s = jc.simulate(m.tessellation, m.scene, dt=r.dt, **CONTROL)
        for a, b in ((r.wall_normal_force, s.wall_normal_force), (r.kinetic_energy, s.kinetic_energy),
                     (r.displacement, s.displacement)):
            worst = max(worst, float(np.max(np.abs(a - b)) / np.max(np.abs(b))))
    return worst


def pool_work(task, cache):
    """A task of ``WorkerPool.imap`` (tests/test_ensemble.py): yields ``task`` items, counting
    its calls in ``cache``; task -1 raises, task -2 kills its worker (after a second, so that
    the items of its earlier tasks have reached the parent), task -3 yields its cores."""
    import os

    cache["calls"] = cache.get("calls", 0) + 1
    if task == -3:
        yield sorted(os.sched_getaffinity(0)), cache["calls"]
    if task == -1:
        raise ArithmeticError("task -1 fails")
    if task == -2:
        import time

        time.sleep(1.0)
        os._exit(3)
    yield from range(task)


if __name__ == "__main__":
    jax.config.update("jax_num_cpu_devices", int(sys.argv[1]))
    if len(sys.argv) > 3:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(coordinator_address=f"127.0.0.1:{sys.argv[4]}", num_processes=2,
                                   process_id=int(sys.argv[3]))
    ms = members(3)
    results = jc.simulate_ensemble(ms, batch_size=int(sys.argv[2]), **CONTROL)
    if jax.process_index() == 0:
        print(json.dumps({"devices": len(jax.devices()), "processes": jax.process_count(),
                          "difference": max_difference(results, ms), "statuses": [r.status for r in results]}))
