"""A real X window for the benchmarks that time the window loop: the user's display, or an Xvfb started here.

VTK picks its window class when it is first imported, and the offscreen parts of the bench pick EGL (no X), so a
window measurement runs in a child process of its own (``python -m MODULE ARGS``) with ``DISPLAY`` set; the child
prints one JSON object as its last line.
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import subprocess
import sys
import time


#: what VTK prints when it cannot open the X display (it then falls back to an EGL window, which has no events)
NO_X_CONNECTION = "bad X server connection"
#: the environment variable that hands a window child the process id of the private Xvfb it draws on (the X server
#: copies every frame a software renderer makes: its CPU is part of what a frame costs on this machine)
X_SERVER_PID_ENV = "IMURIG_BENCH_X_SERVER_PID"
_X_SERVER_PIDS: dict[str, int] = {}          # display name -> pid of the private Xvfb serving it


class NoWindow(RuntimeError):
    """No display and no Xvfb: the window figures are skipped (with this text as the note)."""


@contextlib.contextmanager
def display():
    """Yield an X display name: ``$DISPLAY`` when set, else a private Xvfb (Debian package ``xvfb``) stopped on
    exit. Raises :class:`NoWindow` when there is neither."""
    if os.environ.get("DISPLAY"):
        yield os.environ["DISPLAY"]
        return
    with private_xvfb() as name:
        yield name


@contextlib.contextmanager
def private_xvfb(screen: str = "1280x1024x24", framebuffer_dir: str | None = None):
    """Yield the display name of a new Xvfb server (``screen``: WIDTHxHEIGHTxDEPTH), stopped on exit. Raises
    :class:`NoWindow` when Xvfb is not installed or does not start. ``framebuffer_dir``: Xvfb keeps its screen
    there as an XWD file, ``Xvfb_screen0`` (what the X server shows, for checking a window's pixels)."""
    if shutil.which("Xvfb") is None:
        raise NoWindow("no X display and no Xvfb (apt-get install xvfb): the real-window figures are skipped")
    read, write = os.pipe()
    extra = ["-fbdir", str(framebuffer_dir)] if framebuffer_dir is not None else []
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", screen, "-nolisten", "tcp", *extra],
                            pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    with os.fdopen(read) as f:
        number = f.readline().strip()
    try:
        if not number:
            raise NoWindow("Xvfb did not start: the real-window figures are skipped")
        _wait_accepting(int(number))
        _X_SERVER_PIDS[f":{number}"] = proc.pid
        yield f":{number}"
    finally:
        _X_SERVER_PIDS.pop(f":{number}", None)
        proc.terminate()
        proc.wait(timeout=10)


def _wait_accepting(number: int, timeout_s: float = 10.0) -> None:
    """Wait until display ``number`` accepts a connection on its socket (a VTK window that cannot connect falls
    back to EGL, which has no events)."""
    path = f"/tmp/.X11-unix/X{number}"
    deadline = time.monotonic() + timeout_s
    while True:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
            try:
                sock.connect(path)
                return
            except OSError:
                if time.monotonic() > deadline:
                    raise NoWindow(f"Xvfb :{number} does not accept connections at {path}") from None
        time.sleep(0.05)


def window_env(display_name: str) -> dict[str, str]:
    """The environment of a child that opens a real window on ``display_name`` (not VTK's EGL offscreen window)."""
    env = {k: v for k, v in os.environ.items() if k not in ("VTK_DEFAULT_OPENGL_WINDOW", X_SERVER_PID_ENV)}
    env["DISPLAY"] = display_name
    if display_name in _X_SERVER_PIDS:
        env[X_SERVER_PID_ENV] = str(_X_SERVER_PIDS[display_name])
    return env


def x_server_cpu_s() -> float | None:
    """CPU time (s, user + system) used so far by the private Xvfb this child draws on (:data:`X_SERVER_PID_ENV`);
    None on the user's own display or where ``/proc`` does not say."""
    pid = os.environ.get(X_SERVER_PID_ENV)
    if not pid:
        return None
    try:
        with open(f"/proc/{int(pid)}/stat") as f:
            fields = f.read().rpartition(")")[2].split()   # after the command name, which may hold spaces
    except (OSError, ValueError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")     # utime, stime (fields 14, 15)


def run_child(module: str, args: list[str], display_name: str, timeout_s: float = 300.0, tries: int = 2) -> dict:
    """Run ``python -m module args`` on ``display_name`` (a real window) and return the JSON of its last line.

    A child that fails is run once more (``tries``): VTK falls back to an EGL window, which has no events, when the
    X connection is refused for a moment (seen on a loaded machine); a second failure raises with its last line."""
    env = window_env(display_name)
    for attempt in range(tries):
        proc = subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, env=env,
                              timeout=timeout_s)
        lines = proc.stdout.strip().splitlines()
        if proc.returncode == 0 and lines:
            return json.loads(lines[-1])
    tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    refused = " (the X server refused the connection: VTK fell back to EGL)" if NO_X_CONNECTION in proc.stderr else ""
    raise RuntimeError(f"{module} {' '.join(args)} exited {proc.returncode}{refused}: {tail}")
