"""A parent of two pool workers that prints their pids and waits to be killed (a subprocess of
tests/test_faults.py)."""

import time

from jaxcrush.run.pool import WorkerPool

if __name__ == "__main__":
    with WorkerPool(2) as pool:
        print(" ".join(str(w.pid) for w in pool.workers), flush=True)
        time.sleep(600)
