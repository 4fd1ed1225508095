"""The machine a benchmark run was measured on (CPU, cores, Python and numpy versions, platform, date): the facts
every figure of ``imurig bench`` is read with."""
from __future__ import annotations

import os
import platform
import subprocess
import time
from pathlib import Path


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
            "platform": platform.platform(), "date": time.strftime("%Y-%m-%d"), **source_tree()}


def source_tree() -> dict:
    """The commit the measured code is (``commit``: the checkout's HEAD, None outside a git checkout) and whether
    its tree had changes not committed (``tree_clean``): a figure is of a commit only when the tree was clean."""
    import imurig

    where = Path(imurig.__file__).resolve().parent.parent       # core/ -> the checkout (editable install)
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return {"commit": None, "tree_clean": None}
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=where,
                               capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return {"commit": None, "tree_clean": None}
    return {"commit": head.stdout.strip(), "tree_clean": dirty.returncode == 0 and not dirty.stdout.strip()}
