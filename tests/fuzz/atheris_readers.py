#!/usr/bin/env python3
"""Coverage-guided fuzzing of the recording reader and the samples CSV reader with atheris (libFuzzer).

Optional and not collected by pytest (the hypothesis harnesses beside it run in CI). atheris is on PyPI with
wheels for Linux x86-64; install it anywhere, e.g. ``pip install --target /tmp/atheris atheris``, then::

    PYTHONPATH=/tmp/atheris:. python tests/fuzz/atheris_readers.py recording -atheris_runs=200000
    PYTHONPATH=/tmp/atheris:. python tests/fuzz/atheris_readers.py csv -max_total_time=60

The corpus starts from a real recording (or samples CSV) made from the bundled log. Anything but
:class:`InputError` escaping, or an input over ``-rss_limit_mb``/``-timeout``, is a crash that libFuzzer saves.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import atheris

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

with atheris.instrument_imports():
    from imurig.drivers.recording import RecordingWriter, read_recording, read_recording_bytes
    from imurig.drivers.samples_csv import read_samples_csv
    from imurig.errors import InputError

SCRATCH = Path(tempfile.mkdtemp(prefix="atheris_csv_")) / "fz.csv"


def fuzz_recording(data: bytes) -> None:
    try:
        read_recording_bytes(data).describe()
    except InputError:
        pass


def fuzz_csv(data: bytes) -> None:
    SCRATCH.write_bytes(data)
    try:
        read_samples_csv(SCRATCH)
    except InputError:
        pass


def _seed_corpus(kind: str) -> str:
    corpus = Path(tempfile.mkdtemp(prefix=f"atheris_{kind}_"))
    raw = read_recording(ROOT / "replay_logs" / "broad07_xsens.mcap").raw["ttyUSB0"][:30]
    if kind == "recording":
        path = corpus / "seed.mcap"
        with RecordingWriter(path, metadata={"protocol": "xsens"}, flush_thread=False) as w:
            w.write_event("open", 1.0, port="ttyUSB0", protocol="xsens")
            for t, data in raw:
                w.write_raw("ttyUSB0", data, t * 1e-9)
            w.write_sample("imu", {"t_s": 0.0, "gyro_rad_s": [0.0, 0.1, 0.2], "flags": 0}, 2.0)
    else:
        (corpus / "seed.csv").write_text("t,gx,gy,gz,ax,ay,az\n0.0,0.1,0.2,0.3,0,0,9.8\n0.01,0.1,0.2,0.3,,,\n")
    return str(corpus)


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in ("recording", "csv"):
        raise SystemExit(__doc__)
    kind = sys.argv.pop(1)
    args = sys.argv + ([_seed_corpus(kind)] if not any(os.path.isdir(a) for a in sys.argv[1:]) else [])
    atheris.Setup(args, fuzz_recording if kind == "recording" else fuzz_csv)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
