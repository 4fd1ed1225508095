"""The machine a benchmark run was measured on (CPU, cores, Python and numpy versions, platform, date): the facts
every figure of ``imurig bench`` is read with."""
from __future__ import annotations

import os
import platform
import time


def machine() -> dict:
    """The facts a figure needs to be read with."""
    import numpy

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": numpy.__version__,
            "platform": platform.platform(), "date": time.strftime("%Y-%m-%d")}
