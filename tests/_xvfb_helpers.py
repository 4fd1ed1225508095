"""A virtual X display for the real-window tests, and key presses sent to a window the way a user's keyboard sends
them (xdotool: focus the window, then XTEST key events), so the keys go through X, VTK's interactor and pyvista."""
from __future__ import annotations

import shutil
import subprocess
import time

import pytest

from imurig.cli.bench._window import NoWindow, private_xvfb, window_env  # noqa: F401 (re-exported)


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


def find_window(display: str, name: str, timeout_s: float = 60.0) -> str:
    """The X window id of the first window whose title contains ``name`` (waits for it to be mapped)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        out = subprocess.run(["xdotool", "search", "--onlyvisible", "--name", name], capture_output=True, text=True,
                             env=window_env(display))
        ids = out.stdout.split()
        if ids:
            return ids[0]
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
