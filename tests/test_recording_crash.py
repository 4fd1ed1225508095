"""Crash safety: a child process records a paced real byte stream and is SIGKILLed at random moments.

The child reports through a pipe each read it has handed to the writer. Every killed recording must read back to
a prefix of the source that misses at most the last 0.2 s of what the child reported, and the CLI must say the
file was cut and recover the rest.
"""
from __future__ import annotations

import random
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from _recording_helpers import PORT, bundled_chunks, check_indexed, write_with_sizes
from conftest import ROOT, run_cli
from imurig.drivers.recording import read_recording

MAX_LOSS_S = 0.2
KILLS = 24

CHILD = textwrap.dedent("""
    import os, sys, time
    sys.path.insert(0, sys.argv[3])
    from imurig.drivers.recording import RecordingWriter, read_recording, session_metadata
    source = read_recording(sys.argv[1]).raw[sys.argv[4]]
    w = RecordingWriter(sys.argv[2], metadata=session_metadata(protocol="xsens", port=sys.argv[4]))
    t0_ns = source[0][0]
    start = time.monotonic()
    w.write_event("open", start, port=sys.argv[4], protocol="xsens", baud=115200)
    os.write(1, b"ready\\n")
    for k, (t_ns, data) in enumerate(source):
        due = start + (t_ns - t0_ns) * 1e-9
        pause = due - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        w.write_raw(sys.argv[4], data, due)
        os.write(1, b"%d %.6f\\n" % (k, time.monotonic()))
    w.close()
    os.write(1, b"done\\n")
""")


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """The first ≈3 s of the bundled recording's reads (16 ms apart), as a recording the child replays."""
    chunks = bundled_chunks()[:190]
    path = tmp_path_factory.mktemp("crash") / "source.mcap"
    write_with_sizes(path, chunks)
    return path, chunks


def _record_and_kill(source_path, out_path, kill_after_s):
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(source_path), str(out_path), str(ROOT), PORT],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert proc.stdout.readline() == b"ready\n", proc.stderr.read().decode()
        time.sleep(kill_after_s)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        out, err = proc.stdout.read(), proc.stderr.read()   # read() keeps what readline() buffered ahead
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL, err.decode()
    lines = out.splitlines()
    assert b"done" not in lines, "the child finished before it was killed"
    if out and not out.endswith(b"\n"):
        lines = lines[:-1]            # a report cut by the kill
    written_at = {}                   # read index -> host monotonic time the child handed it to the writer
    for line in lines:
        k, t = line.split()
        written_at[int(k)] = float(t)
    return written_at


def test_sigkill_at_random_moments_loses_at_most_200ms(source, tmp_path):
    source_path, chunks = source
    rnd = random.Random(20261214)
    worst_loss_s = worst_log_s = 0.0
    killed = []
    started = time.monotonic()
    for i in range(KILLS):
        out = tmp_path / f"killed{i:02d}.mcap"
        kill_after_s = 0.0 if i < 2 else rnd.uniform(0.0, 0.7)
        written_at = _record_and_kill(source_path, out, kill_after_s)
        last = max(written_at, default=-1)
        rec = read_recording(out)
        got = [d for _, d in rec.raw.get(PORT, [])]
        assert got == [d for _, d in chunks[:len(got)]], "recovered reads are not the source's prefix"
        # the child may have written one more read after its last report, never more
        assert len(got) <= last + 2
        assert rec.truncated and "cut short" in rec.describe()
        assert rec.metadata.get("protocol") == "xsens" and rec.events[0][1]["event"] == "open"
        first_lost = len(got)
        if first_lost <= last:
            # what was handed to the writer but is not in the file spans at most the last 0.2 s before the kill
            loss = written_at[last] - written_at[first_lost]
            worst_loss_s = max(worst_loss_s, loss)
            assert loss <= MAX_LOSS_S, (i, kill_after_s, last, len(got), loss)
            worst_log_s = max(worst_log_s, chunks[last][0] - (chunks[first_lost - 1][0] if got else 0.0))
        killed.append((out, len(got)))
    assert time.monotonic() - started < 60
    print(f"{KILLS} kills, worst loss {worst_loss_s * 1e3:.0f} ms of writes ({worst_log_s * 1e3:.0f} ms of log)")

    # The CLI reports the cut and recovers the rest, as a user would see it.
    out, n_reads = max(killed, key=lambda k: k[1])
    csv_path = tmp_path / "recovered.csv"
    proc = run_cli("convert", str(out), "-o", str(csv_path))
    assert "cut short" in proc.stderr and f"recovered {n_reads + 1} whole messages" in proc.stderr
    rows = csv_path.read_text().splitlines()
    from imurig.drivers.capture import decode_capture, open_capture
    from imurig.drivers.protocols import make_decoder

    direct = [s for s in decode_capture(open_capture(out), make_decoder("xsens")) if s.gyro_rad_s is not None]
    assert len(rows) - 1 == len(direct) > 0
    proc = run_cli("decode", str(out), "--protocol", "xsens", "-o", str(tmp_path / "d.csv"))
    assert "cut short" in proc.stderr and f"{len(direct)} gyro samples" in proc.stderr

    # convert repairs it into an indexed file that mcap's own reader reads, time ranges included, with the
    # standard channels of what was recovered
    repaired = tmp_path / "repaired.mcap"
    proc = run_cli("convert", str(out), "-o", str(repaired))
    assert "cut short" in proc.stderr and "with the standard channels" in proc.stderr
    rec = read_recording(repaired)
    assert not rec.truncated and [d for _, d in rec.raw[PORT]] == [d for _, d in chunks[:n_reads]]
    # the repaired file says why the original was cut: the reader's reason for it (a kill ends it mid-record, in
    # a record header or without its footer, whichever write it interrupted)
    cut_reason = read_recording(out).truncation_reason
    assert cut_reason and rec.metadata["converted_from_cut_file"] == cut_reason
    assert rec.channels[f"/imu/{PORT}"].messages == len(direct)
    check_indexed(repaired, rec.messages)
