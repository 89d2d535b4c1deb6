"""Worker processes, one per CPU core, each pinned to its core.

On a multi-core CPU this is the fastest way to run many independent members: one XLA
computation keeps only about one core busy, and XLA's intra-op threads spread over several
cores cost more than they give (benchmarks/RESULTS.md, "Ensembles": this pool against host
devices in one process). Workers are started
with ``spawn`` (JAX is not fork-safe), take tasks from one queue as they become free, and send
their items back to the parent, which alone writes results. Ctrl-C, an error or a lost worker
stops every worker; what the parent already received is kept. A worker whose parent dies,
however it dies (``kill -9`` too), ends within about a second.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence

__all__ = ["available_cores", "WorkerPool"]


def available_cores() -> list[int]:
    """The cores this process may run on."""
    return sorted(os.sched_getaffinity(0))


class WorkerPool:
    """``processes`` worker processes, started on entering the context (so that their start-up,
    importing JAX, overlaps the caller's own preparations) and stopped on leaving it.

    ``imap(work, tasks)`` runs ``work(task, cache)`` for every task and yields ``(task index,
    item)`` for every item the generator ``work`` yields, as they arrive. ``work`` must be a
    module-level function (it is pickled by reference); ``cache`` is a dict that lives as long
    as its worker (for compiled programs). With at most as many processes as available cores,
    worker ``k`` is pinned to the ``k``-th core. A failed or abandoned ``imap`` stops the
    workers.
    """

    def __init__(self, processes: int):
        self.processes = processes
        self.workers: list = []

    def __enter__(self):
        ctx = multiprocessing.get_context("spawn")
        cores = available_cores()
        self.todo, self.done = ctx.Queue(), ctx.Queue()
        try:
            for k in range(self.processes):
                w = ctx.Process(target=_serve, args=(self.todo, self.done, os.getpid()), daemon=True, name=f"jaxcrush-worker-{k}")
                # A new process inherits the affinity of the thread that starts it: every thread
                # of the worker (XLA's, BLAS's) is then on its core from the start, as under taskset.
                if self.processes <= len(cores):
                    os.sched_setaffinity(0, {cores[k]})
                try:
                    w.start()
                finally:
                    os.sched_setaffinity(0, cores)
                self.workers.append(w)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        for w in self.workers:
            if w.is_alive():
                w.terminate()
        for w in self.workers:
            w.join()
        self.workers = []

    def imap(self, work: Callable, tasks: Sequence) -> Iterator[tuple[int, object]]:
        for n, task in enumerate(tasks):
            self.todo.put((work, n, task))
        pending = len(tasks)
        try:
            while pending:
                try:
                    n, kind, item = self.done.get(timeout=1.0)
                except queue.Empty:
                    lost = [w for w in self.workers if w.exitcode is not None]
                    if lost:
                        raise RuntimeError(f"worker process {lost[0].name} (pid {lost[0].pid}) died with exit "
                                           f"code {lost[0].exitcode}; its unfinished members are lost") from None
                    continue
                if kind == "error":
                    raise RuntimeError(f"a worker process failed on task {n}:\n{item}")
                if kind == "done":
                    pending -= 1
                else:
                    yield n, item
        finally:
            if pending:  # stopped early (an error, or the caller): no stale items for a later call
                self.__exit__(None, None, None)


def _serve(todo, done, parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the workers
    threading.Thread(target=_end_with_parent, args=(parent,), daemon=True).start()
    cache: dict = {}
    while True:
        work, n, task = todo.get()
        try:
            for item in work(task, cache):
                done.put((n, "item", item))
        except Exception:
            done.put((n, "error", traceback.format_exc()))
            return
        done.put((n, "done", None))


def _end_with_parent(parent: int, period: float = 0.5) -> None:
    """End this worker once ``parent`` (the pid that started it) is gone, the worker then
    re-parented, possibly before the worker got here: a parent killed with SIGKILL cannot
    stop its workers itself."""
    while os.getppid() == parent:
        time.sleep(period)
    os._exit(1)
