"""Shared test fixtures: paths to the bundled real data, and a way to run the CLI as a user would."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
REPLAY_LOGS = ROOT / "replay_logs"
BROAD = REPLAY_LOGS / "broad"
BUNDLED_LOG = REPLAY_LOGS / "broad07_xsens.mcap"

try:
    import imurig.rig  # noqa: F401
except ModuleNotFoundError as exc:   # not installed
    raise pytest.UsageError(f"{exc}: the tests import the installed package; install it first: "
                            f"pip install \".[all]\"") from None
if getattr(sys.modules["imurig"], "__file__", None) is None:   # a namespace package: a folder without __init__.py
    _where = ", ".join(sys.modules["imurig"].__path__)
    raise pytest.UsageError(f"imurig resolves to {_where}, a folder without the package in it (numba's cache of an "
                            f"earlier regular install hides an editable one): remove that folder and reinstall")

# Offscreen rendering for every test that imports pyvista (no X server on CI).
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def run_cli(*args: str, check: bool = True, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``python -m imurig.cli ARGS`` in a subprocess from the repository root, as the installed package."""
    env = dict(os.environ)
    proc = subprocess.run([sys.executable, "-m", "imurig.cli", *args], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"imurig {' '.join(args)} exited {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture
def cli():
    return run_cli
