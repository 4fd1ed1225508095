"""Benchmark of recordings: write cost per message and read-back speed, with the peers measured in the same run.

    python -m imurig.cli.bench.recording [--quick]

Write: :class:`RecordingWriter` (lock, timer flush) against the bare unchunked ``mcap`` ``Writer.add_message``
it wraps and a plain ``file.write`` of the same bytes (the floor). Read: :func:`read_recording` against ``mcap``'s
own ``StreamReader`` and its summary-indexed ``make_reader(...).iter_messages()`` on the bundled log. Replay: a
:class:`Replayer` seek into the bundled log, from its cache and checkpoints against decoding from the start. Every figure is the median of several
runs, with min and max.
"""
from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from imurig.cli.bench._data import bundled_file

BUNDLED_LOG = bundled_file("replay_logs/broad07_xsens.mcap")


def _stats(values: list[float], scale: float = 1.0) -> dict:
    v = [x * scale for x in values]
    return {"median": statistics.median(v), "min": min(v), "max": max(v), "runs": len(v)}


def _time(fn, runs: int) -> list[float]:
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _payloads(n: int) -> list[bytes]:
    from imurig.drivers.recording import read_recording

    raw = read_recording(BUNDLED_LOG).raw["ttyUSB0"]
    return [raw[i % len(raw)][1] for i in range(n)]


def bench_write(n: int, runs: int, folder: Path) -> dict:
    from mcap.writer import CompressionType, Writer

    from imurig.drivers.recording import RecordingWriter

    payloads = _payloads(n)
    path = folder / "w.mcap"

    def ours():
        with RecordingWriter(path, metadata={"protocol": "xsens"}) as w:
            for i, data in enumerate(payloads):
                w.write_raw("ttyUSB0", data, i * 1e-3)

    def bare_mcap():
        with open(path, "wb") as f:
            w = Writer(f, use_chunking=False, compression=CompressionType.NONE)
            w.start()
            ch = w.register_channel("/raw/ttyUSB0", "application/octet-stream", 0)
            for i, data in enumerate(payloads):
                w.add_message(ch, log_time=i * 1_000_000, data=data, publish_time=i * 1_000_000, sequence=i)
            w.finish()

    def plain_file():
        with open(path, "wb") as f:
            for data in payloads:
                f.write(data)

    sample = {"t_s": 1.0, "gyro_rad_s": [0.1, -0.2, 0.3], "accel_m_s2": [0.0, 0.1, 9.81],
              "mag": [20.0, 1.0, -40.0], "mag_unit": "uT", "counter": 7, "flags": 0}

    def ours_json_sample():
        with RecordingWriter(path) as w:
            for i in range(n):
                w.write_sample("imu", sample, i * 1e-3)

    per_msg = 1e6 / n
    result = {
        "messages": n,
        "mean_payload_bytes": sum(map(len, payloads)) / n,
        "recording_writer_us_per_msg": _stats(_time(ours, runs), per_msg),
        "bare_mcap_add_message_us_per_msg": _stats(_time(bare_mcap, runs), per_msg),
        "plain_file_write_us_per_msg": _stats(_time(plain_file, runs), per_msg),
        "recording_writer_json_sample_us_per_msg": _stats(_time(ours_json_sample, runs), per_msg),
    }
    ours_med = result["recording_writer_us_per_msg"]["median"]
    result["ratio_ours_to_bare_mcap"] = ours_med / result["bare_mcap_add_message_us_per_msg"]["median"]
    result["core_share_at_1khz_raw_plus_sample_pct"] = \
        (ours_med + result["recording_writer_json_sample_us_per_msg"]["median"]) * 1e3 / 1e6 * 100
    return result


def bench_read(runs: int) -> dict:
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    from imurig.drivers.recording import read_recording

    size_mb = BUNDLED_LOG.stat().st_size / 1e6
    n = read_recording(BUNDLED_LOG).messages

    def ours():
        read_recording(BUNDLED_LOG)

    def stream_reader():
        with open(BUNDLED_LOG, "rb") as f:
            for _ in StreamReader(f).records:
                pass

    def seeking_reader():
        with open(BUNDLED_LOG, "rb") as f:
            for _ in make_reader(f).iter_messages():
                pass

    out = {"file_mb": size_mb, "messages": n}
    for name, fn in (("read_recording", ours), ("mcap_stream_reader", stream_reader),
                     ("mcap_make_reader_iter_messages", seeking_reader)):
        t = _time(fn, runs)
        out[f"{name}_s"] = _stats(t)
        out[f"{name}_mb_per_s"] = size_mb / statistics.median(t)
        out[f"{name}_msgs_per_s"] = n / statistics.median(t)
    out["ratio_stream_reader_time_to_ours"] = out["mcap_stream_reader_s"]["median"] / out["read_recording_s"]["median"]
    out["agrees_with_mcap_reader"] = agrees_with_mcap_reader(BUNDLED_LOG)
    return out


def agrees_with_mcap_reader(path: Path) -> dict:
    """Our reader against the official ``mcap`` reader on the same file: every raw message (topic ``/raw/<port>``)
    with the same log time and the same bytes, in the same order, and the same message count."""
    from mcap.reader import make_reader

    from imurig.drivers.recording import read_recording

    ours = read_recording(path)
    theirs: dict = {}
    count = 0
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            count += 1
            if channel.topic.startswith("/raw/"):
                theirs.setdefault(channel.topic[len("/raw/"):], []).append((message.log_time, message.data))
    same_raw = set(theirs) == set(ours.raw) and all(
        len(theirs[k]) == len(v) and all(t == lt and d == data   # log times in ns, both
                                         for (t, d), (lt, data) in zip(v, theirs[k]))
        for k, v in ours.raw.items())
    return {"messages_ours": ours.messages, "messages_mcap": count, "raw_messages_identical": bool(same_raw),
            "agree": bool(same_raw and ours.messages == count)}


def bench_seek(runs: int) -> dict:
    """Seek to the end and back to the middle of the bundled log: with the sample cache and decoder checkpoints
    (after one pass), against restarting the decoder and decoding from the start (``cache_samples=0``)."""
    from imurig.drivers.capture import open_capture
    from imurig.drivers.protocols import make_decoder
    from imurig.drivers.replay import Replayer

    capture = open_capture(BUNDLED_LOG)
    cached = Replayer(capture, lambda: make_decoder("xsens"))
    t0 = time.perf_counter()
    n = len(cached.samples_until(float("inf")))
    first_pass_s = time.perf_counter() - t0
    redecode = Replayer(capture, lambda: make_decoder("xsens"), cache_samples=0)
    middle = cached.duration_s / 2 + 0.3
    out = {"log_s": cached.duration_s, "samples": n, "first_pass_s": first_pass_s}
    for name, replayer in (("cached", cached), ("redecode", redecode)):
        out[f"seek_middle_{name}_s"] = _stats(_time(lambda: replayer.seek(middle), runs))
        out[f"seek_end_{name}_s"] = _stats(_time(lambda: replayer.seek(float("inf")), runs))
    out["ratio_redecode_to_cached_middle"] = (out["seek_middle_redecode_s"]["median"]
                                              / out["seek_middle_cached_s"]["median"])
    return out


def run(quick: bool = False) -> dict:
    """Measure and return the figures (JSON-able): write µs/message, read speed, seek time."""
    n, runs = (5_000, 3) if quick else (30_000, 7)
    with tempfile.TemporaryDirectory() as d:
        write = bench_write(n, runs, Path(d))
    return {"recording_write": write, "recording_read": bench_read(3 if quick else 7),
            "recording_seek": bench_seek(3 if quick else 5)}


def _table(figures: dict) -> str:
    lines = []
    for group, values in figures.items():
        if not isinstance(values, dict):
            continue
        lines.append(f"{group}:")
        for key, v in values.items():
            if isinstance(v, dict) and "median" not in v:
                lines.append(f"  {key:44s} " + ", ".join(f"{k}: {x}" for k, x in v.items()))
            elif isinstance(v, dict):
                lines.append(f"  {key:44s} {v['median']:10.4g}  (min {v['min']:.4g}, max {v['max']:.4g}, "
                             f"{v['runs']} runs)")
            else:
                lines.append(f"  {key:44s} {v:10.4g}" if isinstance(v, float) else f"  {key:44s} {v:>10}")
    return "\n".join(lines)


if __name__ == "__main__":
    figures = run(quick="--quick" in sys.argv)
    print(_table(figures))
    if "--json" in sys.argv:
        print(json.dumps(figures, indent=1))
