"""Ctrl-C and SIGTERM end ``imurig record`` and ``imurig live`` cleanly, however the process was started.

Each command is started the way a non-interactive shell starts a background job: with SIGINT inherited as ignored
(the wrapper sets SIG_IGN and execs the command, as ``sh`` does for ``cmd &``), on a pty fed by the fake device,
while two busy loops compete for the CPU. The signal comes at a random moment after the recording has started; the
command must exit with 130 (SIGINT) or 143 (SIGTERM) within 1 s, and leave a recording with its footer that
imurig's reader and the official ``mcap`` reader both read whole."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.reader import make_reader

from _serial_helpers import broad_chunks, wait_until
from conftest import ROOT
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import read_recording
from imurig.errors import InputError
from test_viz_window import xvfb  # noqa: F401 - the Xvfb fixture of the real-window tests

#: exec the command with SIGINT ignored, the state a background job of ``sh -c '... &'`` starts in
SIGINT_IGNORED = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                  "os.execv(sys.argv[1], sys.argv[1:])")
EXIT_BY = {signal.SIGINT: 130, signal.SIGTERM: 143}
RECORD_RUNS = 20
LIVE_RUNS = 5


@pytest.fixture
def busy():
    """Two busy loops for the duration of the test (the load of a shared machine)."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    yield
    for p in procs:
        p.kill()
        p.wait(timeout=10)


@contextmanager
def _command(args: list[str], feeder: PtyFeeder, env: dict | None = None):
    """``imurig ARGS`` started with SIGINT ignored (the pid is the command's own: the wrapper execs it); killed if
    it still runs at the end, then the fake device closed."""
    proc = subprocess.Popen([sys.executable, "-c", SIGINT_IGNORED, sys.executable, "-m", "imurig.cli", *args],
                            cwd=ROOT, env=env or dict(os.environ), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
        feeder.close()


def test_the_wrapper_starts_python_with_sigint_ignored():
    """What the tests below rely on: started this way Python installs no KeyboardInterrupt handler."""
    proc = subprocess.run([sys.executable, "-c", SIGINT_IGNORED, sys.executable, "-c",
                           "import signal; print(signal.getsignal(signal.SIGINT) is signal.SIG_IGN)"],
                          capture_output=True, text=True, timeout=30)
    assert proc.stdout.strip() == "True", proc.stderr


def _recording_started(path) -> bool:
    """The command's file holds raw reads: its port is open, its loop about to run or running."""
    try:
        return bool(read_recording(path).raw)
    except InputError:                      # not there yet, or not even its magic flushed
        return False


def _stop_at_random(proc, out, rng, signum) -> float:
    """Wait until the recording has started, wait a random 0-0.4 s more, send ``signum``; return the seconds from
    the signal to the process's end."""
    assert wait_until(lambda: _recording_started(out) or proc.poll() is not None, timeout_s=60, poll_s=0.02)
    assert proc.poll() is None, proc.communicate()[1]
    time.sleep(rng.uniform(0.0, 0.4))           # a random moment of the loop, the reader or the flush thread
    t_signal = time.monotonic()
    proc.send_signal(signum)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError(f"did not end within 10 s of {signal.Signals(signum).name}") from None
    return time.monotonic() - t_signal


@dataclass
class Run:
    """One command stopped by a signal: what it said and left."""

    signum: int
    returncode: int
    elapsed_s: float              # from the signal to the end of the process
    stderr: str
    out: Path
    port: str
    sent: bytes                   # what the fake device wrote


def _signalled_run(tmp_path: Path, name: str, command, signum: int, seed: int, env: dict | None = None) -> Run:
    """``command(port, out)`` run on a fresh fake device, stopped by ``signum`` at a random moment."""
    link, out = tmp_path / f"tty{name}", tmp_path / f"{name}.mcap"
    feeder = PtyFeeder(broad_chunks(600), speed=1.0, link=link)
    feeder.start()
    with _command(command(str(link), out), feeder, env) as proc:
        elapsed = _stop_at_random(proc, out, random.Random(seed), signum)
        stderr = proc.stderr.read()
    return Run(signum, proc.returncode, elapsed, stderr, out, str(link), feeder.written_bytes())


def _ended_cleanly(run: Run) -> None:
    """Exit 130/143 within 1 s of the signal, one line saying so, and a file with its footer and every message
    (imurig's reader and the official mcap reader agree), holding an unbroken run of what the device sent."""
    name = signal.Signals(run.signum).name
    assert run.returncode == EXIT_BY[run.signum], run.stderr
    assert f"recording closed ({name})" in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert run.elapsed_s < 1.0, f"{run.out.name}: {run.elapsed_s:.2f} s from {name} to the end"
    rec = read_recording(run.out)
    assert not rec.truncated, rec.describe()
    assert rec.events[-1][1]["event"] == "close" and rec.messages > 3
    with open(run.out, "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == rec.messages
    raw = b"".join(d for _, d in rec.raw[run.port.strip("/")])
    assert raw and raw in run.sent


def _record(port: str, out: Path) -> list[str]:
    return ["record", "--port", port, "--baud", "115200", "--protocol", "xsens", "-o", str(out)]


def _live(port: str, out: Path, screenshot: bool = True) -> list[str]:
    args = ["live", "--port", port, "--baud", "115200", "--protocol", "xsens", "-o", str(out), "--lean",
            "--size", "320x240", "--duration", "30"]
    return args + (["--screenshot", str(out.with_suffix(".png"))] if screenshot else [])


def test_record_ends_cleanly_on_signals_at_random_moments_under_load(tmp_path, busy):
    """20 SIGINTs and a SIGTERM, four commands at a time, at random moments of the recording."""
    signals = [signal.SIGINT] * RECORD_RUNS + [signal.SIGTERM]
    with ThreadPoolExecutor(4) as pool:
        runs = list(pool.map(lambda k: _signalled_run(tmp_path, f"r{k}", _record, signals[k], seed=k),
                             range(len(signals))))
    for run in runs:
        _ended_cleanly(run)
    elapsed = sorted(r.elapsed_s for r in runs)
    print(f"record: signal to exit {elapsed[0]:.3f} / {elapsed[len(elapsed) // 2]:.3f} / {elapsed[-1]:.3f} s "
          f"(min / median / max) over {len(runs)} runs")


def test_record_interrupted_while_detecting_the_baud_leaves_no_file(tmp_path):
    """Before the file exists a signal simply interrupts: exit 130 at once, nothing written."""
    feeder = PtyFeeder([], wait_for_reader=False)       # a silent device: detection tries every rate
    out = tmp_path / "r.mcap"
    with _command(["record", "--port", feeder.port_path, "-o", str(out)], feeder) as proc:
        assert wait_until(lambda: feeder.reader_attached(), timeout_s=30)
        t_signal = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=10)
        elapsed = time.monotonic() - t_signal
        stderr = proc.stderr.read()
    assert proc.returncode == 130 and stderr.strip().splitlines()[-1] == "imurig record: interrupted", stderr
    assert elapsed < 1.0 and not out.exists()


def test_live_offscreen_ends_cleanly_on_signals_under_load(tmp_path, busy):
    """``imurig live --screenshot P --duration 30 -o F``: the offscreen loop stops on the signal (4 SIGINTs, a
    SIGTERM), the recording is closed with its footer, and no picture is taken."""
    signals = [signal.SIGINT] * (LIVE_RUNS - 1) + [signal.SIGTERM]
    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(lambda k: _signalled_run(tmp_path, f"live{k}", _live, signals[k], seed=100 + k),
                             range(len(signals))))
    for run in runs:
        _ended_cleanly(run)
        assert f"no screenshot ({signal.Signals(run.signum).name} came first)" in run.stderr
        assert not run.out.with_suffix(".png").exists()
    elapsed = sorted(r.elapsed_s for r in runs)
    print(f"live offscreen: signal to exit {elapsed[0]:.3f} .. {elapsed[-1]:.3f} s over {len(runs)} runs")


def test_live_window_ends_cleanly_on_sigint(tmp_path, xvfb):  # noqa: F811
    """The interactive window loop (``viz.run.run_window``) checks the stop flag once a frame."""
    env = {k: v for k, v in os.environ.items() if k != "VTK_DEFAULT_OPENGL_WINDOW"}
    env.update(DISPLAY=xvfb)
    run = _signalled_run(tmp_path, "window", lambda port, out: _live(port, out, screenshot=False), signal.SIGINT,
                         seed=200, env=env)
    _ended_cleanly(run)


@pytest.mark.parametrize("command", ["record", "live"])
def test_help_gives_the_exit_status_after_a_signal(cli, command):
    help_text = " ".join(cli(command, "--help").stdout.split())
    assert "130 after Ctrl-C/SIGINT and 143 after SIGTERM" in help_text
