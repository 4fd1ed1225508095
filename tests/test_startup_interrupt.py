"""Ctrl-C while ``imurig`` starts (importing its commands, building the parser) ends it with one line and 130, as
Ctrl-C does once a command runs; before, a SIGINT in the first ~0.5 s gave a KeyboardInterrupt traceback.

SIGINT is sent at several delays after the start. The first ~50-100 ms belong to the Python interpreter's own
start-up (its ``site`` module, its standard streams, ``runpy`` finding the module): a signal there ends Python
before any imurig code runs, with Python's own "Fatal Python error: init_...", a traceback through Python's frozen
modules only, or no word at all, which imurig cannot change. Those runs are told apart (no frame of a file in the
repository) and not counted, and most of the delays must land in imurig's own start-up."""
from __future__ import annotations

import signal
import subprocess
import sys
import time

from conftest import BUNDLED_LOG, ROOT

DELAYS_S = (0.05, 0.08, 0.12, 0.16, 0.2, 0.25, 0.3, 0.4, 0.5, 0.7)


def _interrupted_at(delay_s: float, out) -> subprocess.CompletedProcess:
    # The child starts with SIGINT at its default (an interactive terminal's state), whatever pytest inherited.
    proc = subprocess.Popen([sys.executable, "-m", "imurig.cli", "decode", str(BUNDLED_LOG), "-o", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def _python_still_starting(run: subprocess.CompletedProcess) -> bool:
    """The signal came before the interpreter ran any imurig code."""
    if "Fatal Python error: init_" in run.stderr or (run.returncode == -signal.SIGINT and not run.stderr):
        return True
    return "Traceback" in run.stderr and f'File "{ROOT}' not in run.stderr


def _finished_first(run: subprocess.CompletedProcess) -> bool:
    """The decode was done before the signal came (the whole bundled log decodes in well under a second now)."""
    return run.returncode == 0 and "gyro samples written" in run.stderr


def test_ctrl_c_while_starting_gives_one_line_and_130(tmp_path):
    counted = []
    for k, delay in enumerate(DELAYS_S):
        # an output of its own: a run the signal reached after its file was complete keeps it (nothing lost), and
        # the next would refuse to overwrite it
        run = _interrupted_at(delay, tmp_path / f"samples_{k}.csv")
        if _python_still_starting(run) or _finished_first(run):
            continue
        counted.append(delay)
        assert "Traceback" not in run.stderr, f"SIGINT {delay} s after the start:\n{run.stderr}"
        # 130, or ended by SIGINT itself (a shell reports 130 for both): CPython re-raises the signal at exit when
        # the interrupt passed through a C extension's PyRun_String while it was being imported
        assert run.returncode in (130, -signal.SIGINT), f"SIGINT {delay} s after the start: exit {run.returncode}\n{run.stderr}"
        assert run.stderr.strip().splitlines() == [run.stderr.strip().splitlines()[0]]
        assert "interrupted" in run.stderr, run.stderr
    assert len(counted) >= len(DELAYS_S) // 2, f"only the delays {counted} reached imurig's start-up"
