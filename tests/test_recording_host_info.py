"""What a recording says about the machine that made it: the host name and the full command line by default,
nothing of either with ``--no-host-info`` (record and live)."""
from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from _serial_helpers import broad_chunks
from conftest import ROOT, run_cli
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import read_recording, session_metadata


@pytest.mark.parametrize("flag", [[], ["--no-host-info"]], ids=["default", "no-host-info"])
def test_record_stores_the_host_and_command_line_unless_told_not_to(tmp_path, flag):
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(200), speed=1.0, link=link)
    feeder.start()
    out = tmp_path / "r.mcap"
    try:
        proc = subprocess.run([sys.executable, "-m", "imurig.cli", "record", "--port", str(link), "--baud",
                               "115200", "--protocol", "xsens", "-o", str(out), "--duration", "1", "--quiet", *flag],
                              cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        feeder.close()
    assert proc.returncode == 0, proc.stderr
    meta = read_recording(out).metadata
    if flag:
        assert "host" not in meta and "command_line" not in meta
        assert socket.gethostname() not in str(meta) and str(link) not in meta.get("command_line", "")
        assert meta["protocol"] == "xsens" and meta["imurig_version"]       # the rest is kept
    else:
        assert meta["host"] == socket.gethostname() and str(link) in meta["command_line"]


@pytest.mark.parametrize("command", ["record", "live"])
def test_help_says_what_the_metadata_holds(command):
    text = " ".join(run_cli(command, "--help").stdout.split())
    assert "--no-host-info" in text and "host name and the full command line" in text


def test_session_metadata_leaves_them_out_when_asked():
    meta = session_metadata(protocol="xsens", argv=["imurig", "record", "/dev/ttyUSB0"], host_info=False)
    assert "host" not in meta and "command_line" not in meta and meta["protocol"] == "xsens"
    assert session_metadata(argv=["imurig"])["host"] == socket.gethostname()
