"""A live rig recording replays and exports with its own rig alone: ``imurig record --rig RIG --port SENSOR=P``
writes which port drove which sensor into the recording's metadata, and ``replay``/``export`` take that mapping
(an explicit ``--port`` still wins). A rig sensor the recording lacks is named with the ports it has.

The recording is made as a user makes one: two ptys fed with the bundled BROAD trial 07 reads, recorded by
``imurig record`` under ``tests/data/rigs/two_imus.toml`` (sensors imu0, imu1; the ports are called ttyA and
ttyB, so matching by name cannot find them), each port fed a different part of the trial.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from _serial_helpers import broad_chunks
from conftest import DATA, ROOT
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import read_recording

TWO_IMUS = DATA / "rigs" / "two_imus.toml"
POINTER = DATA / "rigs" / "pointer.toml"          # one sensor, "imu": not in the recording


@pytest.fixture(scope="module")
def rig_recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rigrec")
    links = folder / "ttyA", folder / "ttyB"
    out = folder / "pair.mcap"
    # 2.6 s each of two parts of the trial in motion: the two sensors move differently
    feeds = broad_chunks(160, start=3000), broad_chunks(160, start=5000)
    feeders = [PtyFeeder(chunks, speed=2.0, link=link).start() for chunks, link in zip(feeds, links)]
    try:
        proc = subprocess.run([sys.executable, "-m", "imurig.cli", "record", "--port", f"imu0={links[0]}",
                               "--port", f"imu1={links[1]}", "--baud", "115200", "--protocol", "xsens",
                               "--rig", str(TWO_IMUS), "-o", str(out), "--duration", "2.5", "--quiet"],
                              cwd=ROOT, capture_output=True, text=True, timeout=120)
    finally:
        for f in feeders:
            f.close()
    assert proc.returncode == 0, proc.stderr
    rec = read_recording(out, keep_decoded=False)
    channels = [str(link).strip("/") for link in links]
    assert sorted(rec.raw) == sorted(channels)      # (in the order their first reads came: either)
    for c, feeder in zip(channels, feeders):                    # every byte sent, each on its own port
        assert b"".join(data for _, data in rec.raw[c]) == feeder.written_bytes()
    assert rec.metadata["sensors"] == "imu0,imu1"          # what replay and export read
    return out, channels


def test_replay_takes_the_sensor_ports_from_the_recording(cli, rig_recording, tmp_path):
    """``replay REC --rig RIG`` alone: each sensor on the port it was recorded from, the picture drawn."""
    rec, (port_a, port_b) = rig_recording
    png = tmp_path / "pair.png"
    proc = cli("replay", str(rec), "--rig", str(TWO_IMUS), "--screenshot", str(png), "--size", "320x240",
               check=False)
    assert proc.returncode == 0, proc.stderr
    assert f"imu0 = {port_a} (xsens)" in proc.stderr and f"imu1 = {port_b} (xsens)" in proc.stderr
    assert png.stat().st_size > 1000


def test_an_explicit_port_wins_over_the_recorded_mapping(rig_recording):
    """``--port imu0=ttyB --port imu1=ttyA`` swaps them; one ``--port`` moves its sensor and leaves the other
    without a port it would share, which is named."""
    from imurig.rig.channels.recording_rig import sensor_channels
    from imurig.errors import InputError
    from imurig.rig.model import load_rig

    rec, (port_a, port_b) = rig_recording
    rig = load_rig(TWO_IMUS)
    assert sensor_channels(str(rec), [], rig, str(TWO_IMUS)) == {"imu0": port_a, "imu1": port_b}
    assert sensor_channels(str(rec), ["imu0=ttyB", "imu1=ttyA"], rig, str(TWO_IMUS)) == {"imu0": port_b,
                                                                                        "imu1": port_a}
    with pytest.raises(InputError, match="no port for sensor imu1 of .*e.g. --port imu1=" + port_a):
        sensor_channels(str(rec), ["imu0=ttyB"], rig, str(TWO_IMUS))


def test_export_takes_the_sensor_ports_from_the_recording(cli, rig_recording, tmp_path):
    """``export REC --rig RIG`` alone writes the same table as with every ``--port`` spelt out."""
    rec, (port_a, port_b) = rig_recording
    alone, spelt = tmp_path / "alone.csv", tmp_path / "spelt.csv"
    proc = cli("export", str(rec), "--rig", str(TWO_IMUS), "-o", str(alone), check=False)
    assert proc.returncode == 0, proc.stderr
    cli("export", str(rec), "--rig", str(TWO_IMUS), "-o", str(spelt), "--port", f"imu0={port_a}",
        "--port", f"imu1={port_b}")
    assert alone.read_bytes() == spelt.read_bytes()
    table = np.loadtxt(alone, delimiter=",", skiprows=1)
    assert len(table) > 600 and np.isfinite(table).all()
    swapped = tmp_path / "swapped.csv"
    cli("export", str(rec), "--rig", str(TWO_IMUS), "-o", str(swapped), "--port", f"imu0={port_b}",
        "--port", f"imu1={port_a}")
    assert swapped.read_bytes() != alone.read_bytes()       # the --port given is the one used


@pytest.mark.parametrize("command", ["replay", "export"])
def test_a_rig_sensor_missing_from_the_recording_is_named(cli, rig_recording, tmp_path, command):
    """A one-sensor rig whose sensor (imu) the recording does not have: the message names it, the recording's
    ports and the sensors it was recorded as, and how to say which (was: "several ports; choose one")."""
    rec, (port_a, port_b) = rig_recording
    out = ["--screenshot", str(tmp_path / "x.png")] if command == "replay" else ["-o", str(tmp_path / "x.csv")]
    proc = cli(command, str(rec), "--rig", str(POINTER), *out, check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    line, = proc.stderr.strip().splitlines()
    assert f"no port for sensor imu of {POINTER}" in line, line
    assert f"its ports: {port_a}, {port_b}" in line and f"imu0={port_a}, imu1={port_b}" in line
    assert f"--port imu={port_a}" in line and "choose one" not in line
