"""``imurig live --serve`` started as a user starts it, for the tests that watch it with a WebSocket client."""
from __future__ import annotations

import re
import subprocess
import sys

from conftest import ROOT


def start_serving_live(link, out, png, duration_s: float) -> tuple[subprocess.Popen, str, str]:
    """``imurig live`` on the pty ``link`` (Xsens, 115200 baud) recording to ``out`` and serving on a free loopback
    port, offscreen for ``duration_s`` to the screenshot ``png``: ``(process, its ws:// address, its first stderr
    line)`` once it says where it serves (the caller waits for the process and kills it if it must)."""
    cmd = [sys.executable, "-m", "imurig.cli", "live", "--port", f"imu={link}", "--baud", "115200", "--protocol",
           "xsens", "-o", str(out), "--lean", "--size", "320x240", "--duration", f"{duration_s:g}", "--screenshot",
           str(png), "--serve", "127.0.0.1:0"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()
    url = re.search(r"serving the standard channels at (ws://127\.0\.0\.1:\d+)", line)
    if not url:
        proc.kill()
        raise AssertionError(f"imurig live --serve did not say where it serves: {line}")
    return proc, url.group(1), line
