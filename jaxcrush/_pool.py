"""Worker processes, one per CPU core, each pinned to its core.

On a multi-core CPU this is the fastest way to run many independent members: one XLA
computation keeps only about one core busy, and XLA's intra-op threads spread over several
cores cost more than they give (benchmarks/RESULTS.md, ensembles: two pinned processes 1.99x
one pinned core at N = 500, two host devices in one process 1.36-1.63x). Workers are started
with ``spawn`` (JAX is not fork-safe), take tasks from one queue as they become free, and send
their items back to the parent, which alone writes results. Ctrl-C, an error or a lost worker
stops every worker; what the parent already received is kept.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import signal
import traceback
from collections.abc import Callable, Iterator, Sequence

__all__ = ["available_cores", "imap_processes"]


def available_cores() -> list[int]:
    """The cores this process may run on."""
    return sorted(os.sched_getaffinity(0))


def imap_processes(work: Callable, tasks: Sequence, processes: int) -> Iterator[tuple[int, object]]:
    """Run ``work(task, cache)`` for every task in ``processes`` worker processes and yield
    ``(task index, item)`` for every item the generator ``work`` yields, as they arrive.

    ``work`` must be a module-level function (it is pickled by reference); ``cache`` is a dict
    that lives as long as its worker (for compiled programs). With at most as many processes
    as available cores, worker ``k`` is pinned to the ``k``-th core.
    """
    ctx = multiprocessing.get_context("spawn")
    cores = available_cores()
    todo, done = ctx.Queue(), ctx.Queue()
    workers = [ctx.Process(target=_serve, args=(work, {cores[k]} if processes <= len(cores) else None, todo, done),
                           daemon=True, name=f"jaxcrush-worker-{k}") for k in range(processes)]
    for w in workers:
        w.start()
    try:
        for n, task in enumerate(tasks):
            todo.put((n, task))
        for _ in workers:
            todo.put(None)
        pending = len(tasks)
        while pending:
            try:
                n, kind, item = done.get(timeout=1.0)
            except queue.Empty:
                lost = [w for w in workers if w.exitcode not in (None, 0)]
                if lost:
                    raise RuntimeError(f"worker process {lost[0].name} (pid {lost[0].pid}) died with exit code "
                                       f"{lost[0].exitcode}; its unfinished members are lost") from None
                continue
            if kind == "error":
                raise RuntimeError(f"a worker process failed on task {n}:\n{item}")
            if kind == "done":
                pending -= 1
            else:
                yield n, item
    finally:
        for w in workers:
            if w.is_alive():
                w.terminate()
        for w in workers:
            w.join()


def _serve(work, cores, todo, done) -> None:
    # The parent handles Ctrl-C and stops the workers; pin before JAX starts its threads.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if cores is not None:
        os.sched_setaffinity(0, cores)
    cache: dict = {}
    for n, task in iter(todo.get, None):
        try:
            for item in work(task, cache):
                done.put((n, "item", item))
        except Exception:
            done.put((n, "error", traceback.format_exc()))
            return
        done.put((n, "done", None))
