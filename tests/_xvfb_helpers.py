"""A virtual X display for the real-window tests, and key presses sent to a window the way a user's keyboard sends
them (xdotool: focus the window, then XTEST key events), so the keys go through X, VTK's interactor and pyvista."""
from __future__ import annotations

import shutil
import subprocess
import time

import pytest

from imurig.cli.bench._window import NO_X_CONNECTION, NoWindow, private_xvfb, window_env  # noqa: F401 (re-exported)


@pytest.fixture
def xvfb():
    """``DISPLAY`` of a fresh Xvfb server (skips where Xvfb is missing: Debian package xvfb)."""
    try:
        with private_xvfb("800x600x24") as display:
            yield display
    except NoWindow as exc:
        pytest.skip(str(exc))


@pytest.fixture
def keyboard(xvfb):
    """The display, for a test that types keys into its windows (skips where xdotool is missing)."""
    if shutil.which("xdotool") is None:
        pytest.skip("xdotool is not installed (Debian package xdotool)")
    return xvfb


def find_window(display: str, name: str, timeout_s: float = 60.0, proc=None) -> str:
    """The X window id of the first window whose title contains ``name`` (waits for it to be mapped; with
    ``proc``, the process that should open it, stops waiting when it ends and says what it printed)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        out = subprocess.run(["xdotool", "search", "--onlyvisible", "--name", name], capture_output=True, text=True,
                             env=window_env(display))
        ids = out.stdout.split()
        if ids:
            return ids[0]
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"no window called {name!r} on {display}: its process ended (exit "
                                 f"{proc.returncode}):\n{proc.stderr.read()}")
        time.sleep(0.2)
    raise AssertionError(f"no window called {name!r} on {display} after {timeout_s} s")


def press(display: str, window: str, *keys: str, pause_s: float = 0.6) -> None:
    """Focus ``window`` and type each key (X key names: ``t``, ``shift+t``, ``space``, ``plus``), ``pause_s``
    apart so that each is handled in its own frames."""
    env = window_env(display)
    for key in keys:
        subprocess.run(["xdotool", "windowfocus", "--sync", window], env=env, check=True, timeout=10)
        subprocess.run(["xdotool", "key", "--clearmodifiers", key], env=env, check=True, timeout=10)
        time.sleep(pause_s)


#: what VTK prints when it cannot open the X display and falls back to an EGL window (which has no events)


def start_window_child(cmd: list[str], display: str, ready: str | None = None, tries: int = 2, **popen):
    """Start ``cmd`` (a process that opens a real window) on ``display``; with ``ready``, wait for that first line
    on its stdout. Started once more when it ends at once because it could not connect to the X server (seen on a
    loaded CI machine: one connection refused among hundreds); any other early end is returned as it is."""
    for attempt in range(tries):
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=window_env(display), **popen)
        if ready is not None:
            line = proc.stdout.readline().strip()
            if line == ready:
                return proc
        else:
            try:
                proc.wait(3.0)
            except subprocess.TimeoutExpired:
                return proc
        proc.wait(30)
        err = proc.stderr.read()
        if NO_X_CONNECTION not in err or attempt == tries - 1:
            raise AssertionError(f"{cmd[:4]} ended before its window was up (exit {proc.returncode}):\n{err}")
    raise AssertionError("unreachable")
