"""Faults: worker processes end with their parent however it dies."""

import os
import pathlib
import signal
import subprocess
import sys
import time

PARENT = pathlib.Path(__file__).with_name("_pool_parent.py")


def _alive(pid: int) -> bool:
    """Running (not a zombie left for a non-reaping init)."""
    try:
        state = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def test_workers_end_when_their_parent_is_killed():
    proc = subprocess.Popen([sys.executable, str(PARENT)], stdout=subprocess.PIPE, text=True)
    try:
        workers = [int(p) for p in proc.stdout.readline().split()]
        assert len(workers) == 2 and all(_alive(p) for p in workers)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 20
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(p) for p in workers), "workers outlived their SIGKILLed parent"
    finally:
        if proc.poll() is None:
            proc.kill()
