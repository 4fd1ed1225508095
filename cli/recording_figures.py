"""The figures of recordings with standard channels (docs/recording.md), measured in one run:

    python -m imurig.cli.recording_figures [--quick] [--json]

- the channel list of the bundled log (topic, schema, encoding, messages);
- file sizes of the same messages unchunked (as imurig wrote them before, and as ``mcap``'s writer does without
  chunks) and chunked: uncompressed, lz4, zstd (imurig's default);
- write cost per message: ``RecordingWriter.write_raw`` (the serial reader's call) with each compression,
  against ``mcap``'s unchunked ``Writer.add_message`` (the peer) and a plain ``file.write`` (the floor), as
  ``imurig.cli.bench.recording`` measures them (wall time); and the
  cost of the standard channels per sample (Imu encoded and written; a TF message per pose). Wall time per
  message in the calling thread and CPU time of the process per message (the flush thread compresses on the
  other core), median of several runs with min and max.
"""
from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from imurig.cli.bench._data import bundled_file

BUNDLED_LOG = "replay_logs/broad07_xsens.mcap"


def _stats(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "runs": len(values)}


def _per_message(fn, n: int, runs: int) -> dict:
    """µs per message of ``fn`` (which writes ``n`` messages): wall time and process CPU time."""
    wall, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) / n * 1e6)
        cpu.append((time.process_time() - c0) / n * 1e6)
    return {"wall_us": _stats(wall), "cpu_us": _stats(cpu)}


def channel_list(path: Path) -> list[dict]:
    from imurig.drivers.recording import read_recording

    rec = read_recording(path)
    return [{"topic": t, "schema": c.schema.name if c.schema else "", "encoding": c.message_encoding,
             "messages": c.messages} for t, c in sorted(rec.channels.items())]


def _messages(path: Path):
    """Every message of a recording as ``(log_time_ns, topic, data, encoding, schema)``, in log-time order."""
    from imurig.drivers.recording import read_recording

    rec = read_recording(path)
    schemas = {t: c.schema for t, c in rec.channels.items()}
    encodings = {t: c.message_encoding for t, c in rec.channels.items()}
    out = []
    for port, reads in rec.raw.items():
        out += [(t, f"/raw/{port}", d) for t, d in reads]
    for t, ev in rec.events:
        out.append((t, "/events", json.dumps(ev).encode()))
    for topic, msgs in rec.other.items():
        out += [(t, topic, d) for t, d in msgs]
    out.sort(key=lambda m: m[0])
    return [(t, topic, d, encodings[topic], schemas[topic]) for t, topic, d in out]


def file_sizes(path: Path, folder: Path) -> dict:
    """Bytes of the bundled log's messages (raw reads only, and with the standard channels) in each layout."""
    from mcap.writer import CompressionType, Writer

    from imurig.drivers.recording import RecordingWriter

    everything = _messages(path)
    raw_only = [m for m in everything if m[1].startswith(("/raw/", "/events"))]
    out = {}
    for name, messages in (("raw_reads_and_events", raw_only), ("with_standard_channels", everything)):
        sizes = {}
        target = folder / "size.mcap"
        with open(target, "wb") as f:                       # the layout imurig wrote before: no chunks
            w = Writer(f, use_chunking=False, compression=CompressionType.NONE)
            w.start()
            ids = {}
            for t, topic, data, encoding, schema in messages:
                if topic not in ids:
                    sid = w.register_schema(schema.name, schema.encoding, schema.data) if schema else 0
                    ids[topic] = w.register_channel(topic, encoding, sid)
                w.add_message(ids[topic], log_time=t, data=data, publish_time=t)
            w.finish()
        sizes["unchunked"] = target.stat().st_size
        for compression in ("", "lz4", "zstd"):
            with RecordingWriter(target, flush_thread=False, flush_interval_s=float("inf"),
                                 compression=compression) as w:
                for t, topic, data, encoding, schema in messages:
                    w.write_message(topic, data, t, encoding, schema)
            sizes[f"chunked_{compression or 'uncompressed'}"] = target.stat().st_size
        sizes["messages"] = len(messages)
        out[name] = sizes
    return out


def write_cost(path: Path, folder: Path, n: int, runs: int) -> dict:
    """µs per message of the writers on ``n`` of the bundled log's raw reads, and of the standard channels."""
    from imurig.cli.bench.recording import bench_write
    from imurig.drivers.recording import RecordingWriter, read_recording
    from imurig.rig.channels.writer import RigChannels
    from imurig.rig.model import default_rig

    raw = read_recording(path).raw["ttyUSB0"]
    payloads = [raw[i % len(raw)][1] for i in range(n)]
    target = folder / "w.mcap"

    def ours(compression):
        def run():
            with RecordingWriter(target, metadata={"protocol": "xsens"}, compression=compression) as w:
                for i, data in enumerate(payloads):
                    w.write_raw("ttyUSB0", data, i * 1e-3)
        return run

    rig = default_rig("imu")
    rng = np.random.default_rng(0)
    t_ns = np.arange(n, dtype=np.int64) * 1_000_000
    gyro, accel = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)

    def imu_messages():
        with RecordingWriter(target) as w:
            RigChannels(rig, [w]).write_samples("imu", t_ns, gyro, accel, None, "", q)

    def tf_messages():
        with RecordingWriter(target) as w:
            RigChannels(rig, [w]).write_poses({"body": q}, t_ns)

    out = {"messages": n, "mean_raw_payload_bytes": sum(map(len, payloads)) / n}
    for name, fn in (("write_raw_zstd", ours("zstd")), ("write_raw_lz4", ours("lz4")),
                     ("write_raw_uncompressed_chunks", ours("")), ("imu_message_encode_and_write", imu_messages),
                     ("tf_message_encode_and_write", tf_messages)):
        out[name] = _per_message(fn, n, runs)
    # the peers, as the recording benchmark measures them (wall time only): mcap's unchunked writer, file.write
    peers = bench_write(n, runs, folder)
    out["mcap_add_message_unchunked"] = {"wall_us": peers["bare_mcap_add_message_us_per_msg"]}
    out["plain_file_write"] = {"wall_us": peers["plain_file_write_us_per_msg"]}
    return out


def run(quick: bool = False) -> dict:
    path = bundled_file(BUNDLED_LOG)
    n, runs = (5_000, 3) if quick else (30_000, 7)
    with tempfile.TemporaryDirectory() as d:
        return {"channels": channel_list(path), "file_bytes": file_sizes(path, Path(d)),
                "write": write_cost(path, Path(d), n, runs)}


def _table(figures: dict) -> str:
    lines = ["channels of " + BUNDLED_LOG + ":"]
    lines += [f"  {c['topic']:<14} {c['schema'] or '(no schema)':<30} {c['encoding']:<26} {c['messages']:>7}"
              for c in figures["channels"]]
    lines.append("file bytes:")
    for what, sizes in figures["file_bytes"].items():
        lines.append(f"  {what} ({sizes['messages']} messages): " +
                     ", ".join(f"{k} {v:,}" for k, v in sizes.items() if k != "messages"))
    lines.append(f"write cost, µs per message ({figures['write']['messages']} messages; wall in the caller, "
                 f"CPU of the process):")
    for name, v in figures["write"].items():
        if isinstance(v, dict):
            w, c = v["wall_us"], v.get("cpu_us")
            cpu = f"   cpu {c['median']:6.2f} ({c['min']:.2f}-{c['max']:.2f})" if c else ""
            lines.append(f"  {name:<32} wall {w['median']:6.2f} ({w['min']:.2f}-{w['max']:.2f}){cpu}")
    return "\n".join(lines)


if __name__ == "__main__":
    result = run(quick="--quick" in sys.argv)
    print(json.dumps(result, indent=1) if "--json" in sys.argv else _table(result))
