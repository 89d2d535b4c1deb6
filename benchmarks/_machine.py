"""One line naming the machine a benchmark ran on (CPU model, cores, accelerator, versions)."""

from __future__ import annotations

import datetime
import os
import platform


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def describe_machine() -> str:
    import jax

    devices = jax.devices()
    kinds = sorted({d.device_kind for d in devices})
    return (
        f"# {datetime.date.today().isoformat()} | CPU: {cpu_model()} x{os.cpu_count()} | "
        f"JAX {jax.__version__} devices: {len(devices)} x {', '.join(kinds)}"
    )
