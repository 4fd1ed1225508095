"""Every ``.mcap`` and ``.rrd`` imurig writes, put to Rerun's own command line (the ``rerun`` binary of rerun-sdk,
0.47 here): ``rerun mcap check --full`` (structure and timelines, with Rerun's ROS 2 decoders run over every
payload), ``rerun mcap info`` (it counts every message of every channel that mcap's summary does), ``rerun mcap
convert`` then ``rerun rrd verify`` of what it made (Rerun imports the recording), and ``rerun rrd verify`` of each
``.rrd`` imurig writes (the footers included). The bundled logs as they ship, and small files from ``imurig
convert`` (a raw capture to ``.mcap`` and ``.rrd``, a rig recording to ``.rrd``, a cut recording repaired),
``imurig record`` and ``imurig live -o`` on fake devices."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rerun", reason="rerun-sdk (the rerun extra) has Rerun's command line")

from mcap.reader import make_reader  # noqa: E402

from _client_helpers import require  # noqa: E402
from _recording_helpers import bundled_chunks  # noqa: E402
from _serial_helpers import broad_chunks  # noqa: E402
from conftest import REPLAY_LOGS, ROOT, run_cli  # noqa: E402
from imurig.drivers.pty_feeder import PtyFeeder  # noqa: E402
from imurig.drivers.recording import RecordingWriter, read_recording  # noqa: E402

ANSI = re.compile(r"\x1b\[[0-9;]*m")
#: a topic's row of ``rerun mcap check``'s table: status, channel id, chunks, topic, issues
CHECK_ROW = re.compile(r"^(\S+)\s+(\d+)\s+(\d+)\s+(/\S*)\s+(.+)$")
#: a channel's row of ``rerun mcap info``'s table: id, topic, messages
INFO_ROW = re.compile(r"^\s*(\d+)\s+(/\S*)\s+(\d+)\s")


def _rerun() -> str:
    found = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    require(found is not None, "Rerun's command line is not on PATH (pip install rerun-sdk, or imurig[all])")
    return found


def _run(*args) -> str:
    """``rerun ARGS``; its exit status must be 0; stdout and stderr together, without colours."""
    proc = subprocess.run([_rerun(), *map(str, args)], capture_output=True, text=True, timeout=120)
    said = ANSI.sub("", proc.stdout + proc.stderr)
    assert proc.returncode == 0, f"rerun {' '.join(map(str, args))} exited {proc.returncode}:\n{said}"
    return said


def _message_counts(path: Path) -> dict[str, int]:
    """Topic -> messages, from the file's summary as mcap's own reader gives it."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = summary.statistics.channel_message_counts
    return {ch.topic: counts.get(cid, 0) for cid, ch in summary.channels.items()}


def _accepted_mcap(path: Path, tmp_path: Path) -> str:
    """Rerun's checks of one ``.mcap`` (see the module's docstring); returns what ``rerun mcap check`` said."""
    counts = _message_counts(path)
    said = _run("mcap", "check", "--full", path)
    rows = [m.groups() for m in map(CHECK_ROW.match, said.splitlines()) if m]
    assert {r[3] for r in rows} == set(counts), said
    assert all(status == "ok" and issues.strip() == "—" for status, _, _, _, issues in rows), said
    assert "ros2_timestamp" in said            # Rerun's ROS 2 decoders read the Imu/TF stamps
    info = _run("mcap", "info", path)
    assert {m.group(2): int(m.group(3)) for m in map(INFO_ROW.match, info.splitlines()) if m} == counts, info
    rrd = tmp_path / f"{path.stem}.rerun.rrd"
    converted = _run("mcap", "convert", path, "-o", rrd)
    assert all(f"    {topic}," in converted for topic in counts), converted       # one entity per channel
    assert "1 file verified without error" in _run("rrd", "verify", rrd)
    return said


def _accepted_rrd(path: Path) -> None:
    assert "1 file verified without error" in _run("rrd", "verify", path)


@pytest.mark.parametrize("name", ["broad07_xsens.mcap", "arm_pair_xsens.mcap", "full_body_xsens.mcap"])
def test_rerun_accepts_the_bundled_logs(name, tmp_path):
    """The three bundled recordings as they ship (raw reads, events, ROS 2 Imu/MagneticField/TF channels)."""
    said = _accepted_mcap(REPLAY_LOGS / name, tmp_path)
    assert "/imu/" in said and "/tf_static" in said


def test_rerun_accepts_what_convert_writes_and_rejects_a_cut_file(tmp_path):
    """``imurig convert``: 25 s of the bundled log's reads as a raw capture to ``.mcap`` and to ``.rrd``; 6 s of the
    two-IMU arm log (its rig: a tree of three bodies) to ``.rrd``; and a recording cut in the middle (as a crash
    leaves it), which Rerun refuses as it is, repaired by convert into one it accepts."""
    capture = tmp_path / "capture.bin"
    capture.write_bytes(b"".join(data for _, data in bundled_chunks()[:1500]))
    run_cli("convert", str(capture), "--protocol", "xsens", "-o", str(tmp_path / "capture.mcap"))
    run_cli("convert", str(capture), "--protocol", "xsens", "-o", str(tmp_path / "capture.rrd"))
    _accepted_mcap(tmp_path / "capture.mcap", tmp_path)
    _accepted_rrd(tmp_path / "capture.rrd")

    rec = read_recording(REPLAY_LOGS / "arm_pair_xsens.mcap")
    arm = tmp_path / "arm6.mcap"
    t0 = min(reads[0][0] for reads in rec.raw.values())
    with RecordingWriter(arm, metadata=rec.metadata, flush_thread=False) as w:
        for port, reads in rec.raw.items():
            for t, data in reads:
                if t - t0 < 6e9:
                    w.write_raw_log_time(port, data, t)
        for t, event in rec.events[:2]:
            w.write_event_object(event, t)
    proc = run_cli("convert", str(arm), "-o", str(tmp_path / "arm6.rrd"))
    assert "3 traced paths" in proc.stderr
    _accepted_rrd(tmp_path / "arm6.rrd")

    cut = tmp_path / "cut.mcap"
    whole = (tmp_path / "capture.mcap").read_bytes()
    cut.write_bytes(whole[:len(whole) // 2])
    refused = subprocess.run([_rerun(), "mcap", "check", str(cut)], capture_output=True, text=True, timeout=60)
    assert refused.returncode != 0 and "summary is missing or corrupt" in refused.stderr, refused   # it can fail
    run_cli("convert", str(cut), "-o", str(tmp_path / "repaired.mcap"))
    _accepted_mcap(tmp_path / "repaired.mcap", tmp_path)


def test_rerun_accepts_what_record_and_live_write(tmp_path):
    """``imurig record`` and ``imurig live -o`` (offscreen) from fake devices on two ptys, at once."""
    feeders, procs = [], {}
    try:
        for name in ("record", "live"):
            link = tmp_path / f"tty_{name}"
            feeder = PtyFeeder(broad_chunks(200), speed=2.0, link=link)
            feeder.start()
            feeders.append(feeder)
            out = tmp_path / f"{name}.mcap"
            extra = ["--quiet"] if name == "record" else ["--lean", "--size", "320x240", "--screenshot",
                                                          str(tmp_path / "live.png")]
            procs[name] = subprocess.Popen(
                [sys.executable, "-m", "imurig.cli", name, "--port", f"imu={link}", "--baud", "115200", "--protocol",
                 "xsens", "-o", str(out), "--duration", "2", *extra],
                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        said = {name: p.communicate(timeout=120)[1] for name, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        for feeder in feeders:
            feeder.close()
    for name, p in procs.items():
        assert p.returncode == 0, (name, said[name])
        path = tmp_path / f"{name}.mcap"
        counts = _message_counts(path)
        assert counts["/imu/imu"] > 100 and counts["/tf"] == counts["/imu/imu"], (name, counts)
        _accepted_mcap(path, tmp_path)
