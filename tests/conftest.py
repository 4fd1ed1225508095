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


# Commands run inside the test process (a Python start-up saved each: ~1 s, a hundred calls): the ones that start
# no thread, window, signal handler or process pool of their own. Every other command, and any call with
# IMURIG_TEST_SUBPROCESS=1, runs in a subprocess as a user's would.
IN_PROCESS_COMMANDS = {"decode", "integrate", "convert", "export", "calibrate", "devices", "noise"}


def run_cli(*args: str, check: bool = True, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``imurig ARGS`` from the repository root, as the installed package: ``python -m imurig.cli ARGS`` in a
    subprocess, or :func:`imurig.cli.main` in this process with its own stdout, stderr and ``sys.argv`` for the
    commands of :data:`IN_PROCESS_COMMANDS` (the same exit status, output and files)."""
    command = next((a for a in args if not a.startswith("-")), None)
    if command in IN_PROCESS_COMMANDS and "--debug" not in args and not os.environ.get("IMURIG_TEST_SUBPROCESS"):
        proc = _run_in_process(list(args))
    else:
        proc = subprocess.run([sys.executable, "-m", "imurig.cli", *args], capture_output=True, text=True,
                              env=dict(os.environ), cwd=ROOT, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"imurig {' '.join(args)} exited {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def _run_in_process(args: list[str]) -> subprocess.CompletedProcess:
    import contextlib
    import io
    import traceback

    from importlib.util import find_spec

    from imurig.cli import main

    out, err = io.TextIOWrapper(io.BytesIO(), encoding="utf-8"), io.TextIOWrapper(io.BytesIO(), encoding="utf-8")
    argv, cwd = sys.argv, os.getcwd()
    sys.argv = [find_spec("imurig.cli.__main__").origin, *args]      # what the metadata's command line is made of, as in a subprocess
    os.chdir(ROOT)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(args)
            except SystemExit as exc:        # argparse: --help, --version, a bad option
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
                if exc.code is not None and not isinstance(exc.code, int):
                    print(exc.code, file=sys.stderr)
            except Exception:                # what Python prints for an uncaught error, and its exit status
                traceback.print_exc()
                code = 1
    finally:
        sys.argv = argv
        os.chdir(cwd)

    def text(stream) -> str:
        stream.flush()
        return stream.buffer.getvalue().decode("utf-8")

    return subprocess.CompletedProcess([sys.executable, "-m", "imurig.cli", *args], int(code), text(out), text(err))


@pytest.fixture
def cli():
    return run_cli
