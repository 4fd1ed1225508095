"""Reader capacity: how many simulated 1 kHz sensors the serial sources alone keep with no loss on this machine.

This is the readers only (no estimator, no rig posing, no view; recording in a separate 4-sensor run): the whole
live pipeline with the view is ``cli/bench/pipeline.py``. Each sensor is a pty fed by a separate process (so the
feeder's CPU is not counted) with Xsens MTData2 frames at 1 kHz, written every millisecond, at a virtual 921600
baud (a pty does not pace bytes; 921600 baud carries twice a 1 kHz stream's 47 kB/s); this process runs one
:class:`SerialSource` per pty and drains them at 60 Hz as the rig stream would (one block a source). A run
counts frames sent and samples
received (and checks the device counters are consecutive),
and measures the CPU of the reader threads and of the whole process. The peer, measured in the same run, is the
same decoder fed the same bytes with no serial port at all: the ratio is what the live path costs on top.
"""
from __future__ import annotations

import multiprocessing
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from imurig.drivers.sample import FLAG_GAP_BEFORE
from imurig.cli.bench._data import bundled_file

RATE_HZ = 1000.0
BAUD = 921600
DRAIN_PERIOD_S = 1 / 60
LATENCY_BINS = 100_000            # 10 µs bins up to 1 s
MOTION_LOG = str(bundled_file("replay_logs/broad07_xsens.mcap"))


def rss_mb() -> float:
    """Resident set size of this process now, MB."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * resource.getpagesize() / 1e6
    except OSError:
        return float("nan")


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far, MB (Linux reports ru_maxrss in kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def run_load(n_sensors: int, seconds: float, rate_hz: float = RATE_HZ, write_period_s: float = 0.001,
             progress=None, progress_every_s: float = 60.0, record_to: str | Path | None = None,
             transport: str = "pty") -> dict:
    """Feed ``n_sensors`` ptys at ``rate_hz`` for ``seconds`` and read them live; return the counts and costs.
    With ``record_to``, every source also records into that MCAP file (raw reads, events, sample copies);
    ``transport`` "udp": the sensors send datagrams (one per write, ``write_period_s`` apart) to loopback UDP ports.

    Figures: ``sent``/``received``/``lost`` (summed over sensors), ``gaps`` (samples flagged gap-before),
    ``queue_dropped``, ``checksum_errors``, ``reader_cpu_pct_per_sensor`` (reader thread CPU / wall time),
    ``process_cpu_pct_per_sensor`` (all of this process, drain loop included), RSS at start and end (MB).
    """
    from imurig.drivers.pty_feeder import feed_sensors_process
    from imurig.drivers.read_loop import ReadLoop
    from imurig.drivers.recording import RecordingWriter
    from imurig.drivers.serial_source import SerialSource

    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=feed_sensors_process,
                       args=(child, n_sensors, rate_hz, seconds, write_period_s, MOTION_LOG, transport),
                       daemon=True)
    proc.start()
    sources = []
    read_loop = ReadLoop()         # as live and record read their ports: one reader thread for all
    writer = RecordingWriter(record_to) if record_to is not None else None
    recorder = writer
    try:
        if not parent.poll(60):
            raise RuntimeError("feeder process did not start")
        paths = parent.recv()
        # Latency of the last sample of each read, device due time -> received, in 10 µs bins (bounded memory).
        histogram = np.zeros(LATENCY_BINS, dtype=np.int64)
        period_s = 1.0 / rate_hz

        def tap(samples, rx_time_s: float) -> None:
            latency_s = rx_time_s - (t_start + (samples[-1].counter + 1) * period_s)
            histogram[min(max(int(latency_s * 1e5), 0), LATENCY_BINS - 1)] += 1

        sources = [SerialSource(p, BAUD, "xsens", sensor_id=f"s{i}", recorder=recorder, tap=tap,
                                read_loop=read_loop).start() for i, p in enumerate(paths)]
        received = [0] * n_sensors
        last_counter = [None] * n_sensors
        breaks = 0
        gaps = 0
        rss_start = rss_mb()
        peak_start = peak_rss_mb()
        cpu0, t0 = time.process_time(), time.monotonic()
        t_start = time.monotonic() + 0.02          # the feeder's clock starts here (read by tap at call time)
        parent.send(("go", t_start))
        counts = None
        next_progress = t0 + progress_every_s
        while True:
            time.sleep(DRAIN_PERIOD_S)
            for i, src in enumerate(sources):
                batch = src.drain_block()             # as the rig stream drains a source
                if not len(batch):
                    continue
                received[i] += len(batch)
                prev = last_counter[i]
                counters = batch.counter
                steps = np.diff(counters, prepend=counters[0] - 1 if prev is None else prev)
                breaks += int(np.count_nonzero(steps != 1))
                gaps += int(np.count_nonzero(batch.flags & FLAG_GAP_BEFORE))
                last_counter[i] = int(counters[-1])
            if counts is None and parent.poll():
                counts = parent.recv()
            if counts is not None and sum(received) >= sum(counts["sent"]):
                break
            if counts is not None and time.monotonic() - t0 > counts["seconds"] + 5.0:
                break                                  # what has not arrived 5 s after the end is lost
            if progress and time.monotonic() >= next_progress:
                next_progress += progress_every_s
                progress(f"{time.monotonic() - t0:6.0f} s: {sum(received)} samples, RSS {rss_mb():.1f} MB")
        wall = counts["seconds"]
        cpu = time.process_time() - cpu0
        for src in sources:
            src.stop()
        statuses = [src.status for src in sources]
        read_loop.close()
        # the loop's thread reads every port: its CPU shared out, plus each source's own (reconnects)
        reader_cpu = [src.thread_cpu_s + read_loop.thread_cpu_s / n_sensors for src in sources]
        parent.send("close")
        proc.join(10)
    finally:
        for src in sources:
            if src.running:
                src.stop()
        read_loop.close()
        if writer is not None:
            writer.close()
        if proc.is_alive():
            proc.kill()
    sent = sum(counts["sent"])
    return {
        "sensors": n_sensors, "rate_hz": rate_hz, "seconds": round(wall, 3),
        "sent": sent, "received": sum(received), "lost": sent - sum(received), "counter_breaks": breaks,
        "gaps": gaps, "queue_dropped": sum(s.queue_dropped for s in statuses),
        "checksum_errors": sum(s.checksum_errors for s in statuses),
        "overrun_bytes": sum(counts["overrun_bytes"]),
        "reads_per_s_per_sensor": round(sum(s.reads for s in statuses) / wall / n_sensors, 1),
        "reader_cpu_pct_per_sensor": round(100 * statistics.mean(reader_cpu) / wall, 2),
        "process_cpu_pct_per_sensor": round(100 * cpu / wall / n_sensors, 2),
        "feeder_cpu_pct": round(100 * counts["feeder_cpu_s"] / wall, 1),
        "latency_ms": _percentiles(histogram),
        "rss_start_mb": round(rss_start, 1), "rss_end_mb": round(rss_mb(), 1),
        "peak_rss_start_mb": round(peak_start, 1), "peak_rss_end_mb": round(peak_rss_mb(), 1),
    }


def _percentiles(histogram: np.ndarray) -> dict:
    """Median, 99th percentile and max (ms) of a latency histogram in 10 µs bins."""
    total = int(histogram.sum())
    if not total:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan"), "reads": 0}
    cum = np.cumsum(histogram)
    at = lambda q: round(float(np.searchsorted(cum, q * total)) * 0.01, 2)   # noqa: E731
    return {"median": at(0.5), "p99": at(0.99), "max": round(float(np.flatnonzero(histogram)[-1]) * 0.01, 2),
            "reads": total}


def no_loss(figures: dict) -> bool:
    return figures["lost"] == 0 and figures["counter_breaks"] == 0 and figures["queue_dropped"] == 0 \
        and figures["checksum_errors"] == 0 and figures["overrun_bytes"] == 0


def decode_only_cpu_us_per_sample(n_samples: int, repeats: int) -> list[float]:
    """The peer: the same decoder and the same 1 ms chunks of frames, no port, no thread (CPU µs per sample)."""
    from imurig.drivers.pty_feeder import SimulatedXsens, _broad_motion
    from imurig.drivers.xsens import XsensDecoder

    gyro, accel = _broad_motion(MOTION_LOG)
    sim = SimulatedXsens(RATE_HZ, gyro, accel)
    chunks = [sim.frames(1) for _ in range(n_samples)]
    out = []
    for _ in range(repeats):
        decoder = XsensDecoder()
        t = time.process_time()
        for chunk in chunks:
            decoder.feed(chunk, 0.0)
        out.append((time.process_time() - t) / n_samples * 1e6)
    return out


def _stat(values: list[float]) -> dict:
    return {"median": round(statistics.median(values), 3), "min": round(min(values), 3),
            "max": round(max(values), 3), "runs": len(values)}


def run(quick: bool = False) -> dict:
    """Sustained no-loss capacity at 1 kHz per sensor, with per-sensor CPU, and the decode-only peer."""
    seconds = 2.0 if quick else 5.0
    repeats = 1 if quick else 2
    loads = (1, 4) if quick else (1, 4, 8, 16)
    per_load = {}
    best = 0
    for n in loads:
        if per_load and not all(f["no_loss"] for f in per_load.values()):
            break                                       # a lighter load already lost samples
        runs = [run_load(n, seconds) for _ in range(repeats)]
        ok = all(no_loss(r) for r in runs)
        per_load[str(n)] = {
            "no_loss": ok, "lost": [r["lost"] for r in runs], "sent": [r["sent"] for r in runs],
            "reader_cpu_pct_per_sensor": _stat([r["reader_cpu_pct_per_sensor"] for r in runs]),
            "process_cpu_pct_per_sensor": _stat([r["process_cpu_pct_per_sensor"] for r in runs]),
            "reads_per_s_per_sensor": _stat([r["reads_per_s_per_sensor"] for r in runs]),
            "latency_ms_median": _stat([r["latency_ms"]["median"] for r in runs]),
            "latency_ms_p99": _stat([r["latency_ms"]["p99"] for r in runs]),
        }
        if ok:
            best = max(best, n)
    loads = tuple(int(n) for n in per_load)
    udp = _udp_loads((4,) if quick else (1, 4, 8, 16), seconds, repeats)
    # Peer: the same 4-sensor load with every source recording to one MCAP file.
    with tempfile.TemporaryDirectory() as tmp:
        rec_runs = [run_load(4, seconds, record_to=Path(tmp) / f"bench{i}.mcap") for i in range(repeats)]
        recording_mb = (Path(tmp) / "bench0.mcap").stat().st_size / 1e6
    recording = {
        "no_loss": all(no_loss(r) for r in rec_runs), "lost": [r["lost"] for r in rec_runs],
        "process_cpu_pct_per_sensor": _stat([r["process_cpu_pct_per_sensor"] for r in rec_runs]),
        "file_mb_per_min_per_sensor": round(recording_mb / seconds * 60 / 4, 2),
    }
    # CPU % of one core per sensor at RATE_HZ -> µs of CPU per sample
    live_us = {n: f["process_cpu_pct_per_sensor"]["median"] * 1e4 / RATE_HZ for n, f in per_load.items()}
    peer = decode_only_cpu_us_per_sample(2000 if quick else 20000, repeats)
    one = live_us[str(loads[0])]
    at = "4" if "4" in per_load else str(loads[0])
    return {
        "reader_sensors_1khz_no_loss": best,
        "reader_scope": "decode, queue, 60 Hz drain; no estimator, posing, recording or view; "
                        f"{BAUD}-baud lines (virtual: ptys)",
        # device -> sample ready to drain, 4 sensors at 1 kHz (frames written by the device every ~1 ms)
        "reader_latency_ms": {"median": per_load[at]["latency_ms_median"]["median"],
                              "p99": per_load[at]["latency_ms_p99"]["median"]},
        "no_loss_at_every_load_tried": best == loads[-1],    # then the capacity is at least this
        "sensors_tried": list(loads),
        "seconds_per_run": seconds,
        "loads": per_load,
        "live_cpu_us_per_sample": {"reader_only_1_sensor": round(one, 2),
                                   "reader_only_by_load": {n: round(v, 2) for n, v in live_us.items()},
                                   "decode_only": _stat(peer)["median"]},
        "decode_only_cpu_us_per_sample": _stat(peer),
        "recording_4_sensors": recording,
        "recording_over_not_recording_cpu": round(recording["process_cpu_pct_per_sensor"]["median"]
                                                  / per_load["4"]["process_cpu_pct_per_sensor"]["median"], 2)
        if "4" in per_load else None,
        "live_over_decode_only": round(one / statistics.median(peer), 2),
        **udp,
    }


def _udp_loads(loads: tuple[int, ...], seconds: float, repeats: int) -> dict:
    """The same reader capacity over loopback UDP: each sensor a sender process's socket, one datagram per 1 ms
    write (a frame, or the frames due), read by the same sources and read loop as the ptys."""
    per_load = {}
    best = 0
    for n in loads:
        if per_load and not all(f["no_loss"] for f in per_load.values()):
            break
        runs = [run_load(n, seconds, transport="udp") for _ in range(repeats)]
        ok = all(no_loss(r) for r in runs)
        per_load[str(n)] = {
            "no_loss": ok, "lost": [r["lost"] for r in runs], "sent": [r["sent"] for r in runs],
            "process_cpu_pct_per_sensor": _stat([r["process_cpu_pct_per_sensor"] for r in runs]),
            "reads_per_s_per_sensor": _stat([r["reads_per_s_per_sensor"] for r in runs]),
            "latency_ms_p99": _stat([r["latency_ms"]["p99"] for r in runs]),
        }
        if ok:
            best = max(best, n)
    return {"udp_sensors_1khz_no_loss": best, "udp_sensors_tried": [int(n) for n in per_load],
            "udp_no_loss_at_every_load_tried": best == int(list(per_load)[-1]),
            "udp_scope": "as the serial readers, over loopback UDP: one datagram per 1 ms write, each its own read",
            "udp_loads": per_load}


def _table(figures: dict) -> str:
    at_least = "at least " if figures["no_loss_at_every_load_tried"] else ""
    lines = [f"sensors at 1 kHz the readers alone keep with no loss: {at_least}"
             f"{figures['reader_sensors_1khz_no_loss']} "
             f"(tried {figures['sensors_tried']}, {figures['seconds_per_run']} s runs)",
             f"{'sensors':>8} {'no loss':>8} {'reader CPU %/sensor':>20} {'process CPU %/sensor':>21} {'reads/s':>9}"
             f" {'latency ms median':>18} {'p99':>7}"]
    for n, f in figures["loads"].items():
        lines.append(f"{n:>8} {str(f['no_loss']):>8} {f['reader_cpu_pct_per_sensor']['median']:>20} "
                     f"{f['process_cpu_pct_per_sensor']['median']:>21} {f['reads_per_s_per_sensor']['median']:>9}"
                     f" {f['latency_ms_median']['median']:>18} {f['latency_ms_p99']['median']:>7}")
    if "udp_loads" in figures:
        lines.append(f"over loopback UDP: {'at least ' if figures['udp_no_loss_at_every_load_tried'] else ''}"
                     f"{figures['udp_sensors_1khz_no_loss']} with no loss; by load (sensors: no loss, process CPU "
                     f"%/sensor, reads/s): " + "; ".join(
                         f"{n}: {f['no_loss']}, {f['process_cpu_pct_per_sensor']['median']}, "
                         f"{f['reads_per_s_per_sensor']['median']}" for n, f in figures["udp_loads"].items()))
    peer = figures["decode_only_cpu_us_per_sample"]
    lines.append(f"CPU per sample: readers {figures['live_cpu_us_per_sample']['reader_only_1_sensor']} µs, "
                 f"decode only "
                 f"{peer['median']} µs (min {peer['min']}, max {peer['max']}): live/decode-only = "
                 f"{figures['live_over_decode_only']}x")
    rec = figures["recording_4_sensors"]
    lines.append(f"4 sensors recording to MCAP: no loss {rec['no_loss']}, process CPU "
                 f"{rec['process_cpu_pct_per_sensor']['median']} %/sensor "
                 f"({figures['recording_over_not_recording_cpu']}x not recording), "
                 f"{rec['file_mb_per_min_per_sensor']} MB per minute per sensor")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    print(_table(run(quick="--quick" in sys.argv)))
