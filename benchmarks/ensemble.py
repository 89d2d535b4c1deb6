"""Ensemble throughput: members per hour, against the same members run on one pinned core.

    python benchmarks/ensemble.py [--cells 500 2000] [--batches 1 2 4 8 16 32] [--members 8]
                                  [--steps 400] [--configs NAME ...] [--json out.jsonl]
                                  [--case A] [--alpha-sweep] [--kernel auto]

Every configuration runs the same ``--members`` members for at least ``--steps`` steps each:
diametral members on the replicate tessellations of seeds 0, 1, ..., or with ``--alpha-sweep``
an alpha sweep on one tessellation (seed 0; three contacts, alpha spread evenly over 0-60 deg),
of ``--case``, the solve's iterations run by ``--kernel`` (``Solver.kernel``), each (no stop criterion; runs end at the first chunk boundary past it,
the same in every configuration, so every configuration does the same work) in a fresh
process, and reports run time without compilation and the steps each member took:

* ``pinned``: one XLA device, batch 1, the process pinned to core 0 (``taskset -c 0``): the
  baseline;
* ``1dev-bB``: one XLA device, batches of B members vmapped;
* ``2dev-bB``: two XLA host devices (``jax_num_cpu_devices=2``), the member axis sharded;
* ``2proc``: two processes, each pinned to its own core, each running half of the members;
* ``pool-bB``: ``simulate_ensemble(processes=2)``, the default of ``jaxcrush sweep`` and
  ``reproduce`` on a CPU: one unpinned parent spawns two worker processes pinned to their
  cores, which take batches of B members as they become free (spawn and import included);
* ``2dist-bB``: two processes, each pinned to its own core, joined by ``jax.distributed``
  (coordinator on 127.0.0.1, gloo collectives): one ensemble whose batches of B members are
  sharded over the two processes' devices, in lockstep (the multi-host layout of
  docs/cluster.md, on one host).

members/hour = members / run time x 3600, and the speed-up over ``pinned``.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
PORT = 12391


def worker(args) -> None:
    import jax

    jax.config.update("jax_num_cpu_devices", args.devices)
    if args.port:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(coordinator_address=f"127.0.0.1:{args.port}", num_processes=2,
                                   process_id=args.process_id)
    import jaxcrush as jc

    picked = range(args.first, args.first + args.count)
    if args.alpha_sweep:
        tess = jc.tessellate_cylinder(args.cells, seed=0)
        scenes = [jc.Scene.three_contacts(math.radians(60.0 * k / max(1, args.members - 1)), args.case)
                  for k in picked]
        members = [jc.Member(tess, s) for s in scenes]
    else:
        members = [jc.Member(jc.tessellate_cylinder(args.cells, seed=s), jc.Scene.diametral(args.case)) for s in picked]
    members = [dataclasses.replace(m, scene=dataclasses.replace(
        m.scene, solver=dataclasses.replace(m.scene.solver, kernel=args.kernel))) for m in members]
    t0 = time.perf_counter()
    results = jc.simulate_ensemble(members, batch_size=args.batch, max_displacement=1.0, stop_after_peak=None,
                                   max_steps=args.steps, records_per_chunk=args.records_per_chunk, progress=False,
                                   processes=args.processes)
    total = time.perf_counter() - t0
    compile_s = results[0].compile_time
    print(json.dumps({"run_s": total - compile_s, "compile_s": compile_s, "steps": [r.steps for r in results]}))


def launch(cells, count, first, batch, devices, steps, records, scenes, core=None, port=0, process_id=0, processes=1):
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--cells", str(cells), "--count", str(count), *scenes,
           "--first", str(first), "--batch", str(batch), "--devices", str(devices), "--steps", str(steps),
           "--port", str(port), "--process-id", str(process_id), "--records-per-chunk", str(records),
           "--processes", str(processes)]
    if core is not None:
        cmd = ["taskset", "-c", str(core)] + cmd
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)


def collect(procs) -> dict:
    outs = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    return {"run_s": max(o["run_s"] for o in outs), "compile_s": max(o["compile_s"] for o in outs),
            "steps": sorted({s for o in outs for s in o["steps"]})}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--cells", type=int, nargs="+", default=[500, 2000])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32])
    ap.add_argument("--members", type=int, default=8)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--count", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--first", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--batch", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--devices", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--process-id", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--processes", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--configs", nargs="+", default=None,
                    help="run only these configurations (names as in the table) beside the pinned baseline")
    ap.add_argument("--records-per-chunk", type=int, default=5,
                    help="records per chunk: the runs end at the first chunk boundary past --steps")
    ap.add_argument("--json", default=None)
    ap.add_argument("--case", choices=("A", "B"), default="A")
    ap.add_argument("--alpha-sweep", action="store_true",
                    help="members: an alpha sweep on one tessellation instead of replicate tessellations")
    ap.add_argument("--kernel", choices=("auto", "native", "xla"), default="auto", help="Solver.kernel")
    args = ap.parse_args()
    if args.worker:
        args.cells = args.cells[0]
        return worker(args)
    sys.path.insert(0, HERE)
    from _machine import describe_machine

    print(describe_machine())
    kind = "an alpha sweep on one tessellation" if args.alpha_sweep else "diametral, one tessellation each"
    print(f"{args.members} members ({kind}, case {args.case}, kernel {args.kernel}), >= {args.steps} steps each "
          f"({args.records_per_chunk} records per chunk); run time without compilation")
    print("| N | configuration | steps/member | run s | compile s | members/hour | x pinned |")
    print("|---|---|---|---|---|---|---|")
    m, s = args.members, args.steps
    scenes = ["--members", str(m), "--case", args.case, "--kernel", args.kernel] + (["--alpha-sweep"] if args.alpha_sweep else [])
    start = functools.partial(launch, records=args.records_per_chunk, scenes=scenes)
    for n in args.cells:
        configs = [("pinned", lambda: [start(n, m, 0, 1, 1, s, core=0)])]
        for b in args.batches:
            if b <= m:
                configs.append((f"1dev-b{b}", lambda b=b: [start(n, m, 0, b, 1, s)]))
                if b >= 2:
                    configs.append((f"2dev-b{b}", lambda b=b: [start(n, m, 0, b, 2, s)]))
        configs.append(("2proc", lambda: [start(n, m // 2, 0, 1, 1, s, core=0),
                                          start(n, m - m // 2, m // 2, 1, 1, s, core=1)]))
        for b in args.batches:
            if b <= m:
                configs.append((f"pool-b{b}", lambda b=b: [start(n, m, 0, b, 1, s, processes=2)]))
        for b in args.batches:
            if 2 <= b <= m:
                configs.append((f"2dist-b{b}", lambda b=b: [start(n, m, 0, b, 1, s, core=k, port=PORT, process_id=k)
                                                            for k in (0, 1)]))
        if args.configs:
            configs = [c for c in configs if c[0] == "pinned" or c[0] in args.configs]
        base = None
        for name, begin in configs:
            out = collect(begin())
            rate = m / out["run_s"] * 3600
            base = rate if base is None else base
            steps = "/".join(str(x) for x in out["steps"])
            print(f"| {n} | {name} | {steps} | {out['run_s']:.1f} | {out['compile_s']:.1f} | {rate:.0f} "
                  f"| {rate / base:.2f} |", flush=True)
            if args.json:
                with open(args.json, "a") as f:
                    f.write(json.dumps({"n": n, "config": name, **out, "members_per_hour": rate, "members": m,
                                        "case": args.case, "alpha_sweep": args.alpha_sweep,
                                        "kernel": args.kernel}) + "\n")


if __name__ == "__main__":
    main()
