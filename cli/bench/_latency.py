"""The latency bench's own logic, apart from any window: which frame showed which written sample, and the figures
of runs and sets of runs.

Writes and frames are paired by a sample counter, not by order: the bench stamps message k with its index (the
device's PacketCounter and SampleTimeFine, :func:`restamp_xsens`), the stream carries the device time to the
frame, and per frame the view's newest pose gives the newest index shown. A sample the stream dropped, a message
that arrived twice, or a frame that shows nothing new then cannot shift every later pairing by one, as pairing the
k-th write with the k-th sample drawn would.
"""
from __future__ import annotations

import statistics
import struct

import numpy as np

XDI_PACKET_COUNTER = 0x1020
XDI_SAMPLE_TIME_FINE = 0x1060
TICKS_HZ = 10_000               # SampleTimeFine ticks per second
FIRST_TICK = 1_000_000          # message 0's SampleTimeFine (100 s: no time near 0 on the device's clock)


def restamp_xsens(messages: list[bytes], rate_hz: float) -> list[bytes]:
    """The Xbus MTData2 ``messages`` with message k's PacketCounter set to k (mod 2^16) and its SampleTimeFine to
    ``FIRST_TICK + k · 10000 / rate_hz`` ticks (checksums recomputed; every other item kept): sample k's device time
    is then :func:`index_time_s` (k). Raises ValueError for a message without both items."""
    from imurig.drivers.xsens import build_message

    ticks = TICKS_HZ / rate_hz
    out = []
    for k, msg in enumerate(messages):
        if msg[3] == 0xFF:
            size, start = struct.unpack(">H", msg[4:6])[0], 6
        else:
            size, start = msg[3], 4
        payload = bytearray(msg[start:start + size])
        found = set()
        i = 0
        while i + 3 <= len(payload):
            xdi, n = struct.unpack(">HB", payload[i:i + 3])
            if xdi == XDI_PACKET_COUNTER and n == 2:
                payload[i + 3:i + 5] = struct.pack(">H", k & 0xFFFF)
                found.add(xdi)
            elif xdi == XDI_SAMPLE_TIME_FINE and n == 4:
                payload[i + 3:i + 7] = struct.pack(">I", int(round(FIRST_TICK + k * ticks)) & 0xFFFFFFFF)
                found.add(xdi)
            i += 3 + n
        if found != {XDI_PACKET_COUNTER, XDI_SAMPLE_TIME_FINE}:
            raise ValueError(f"message {k} has no PacketCounter or no SampleTimeFine: it cannot be counted")
        out.append(build_message(msg[2], bytes(payload), bid=msg[1]))
    return out


def index_time_s(k, rate_hz: float):
    """The device time (s) :func:`restamp_xsens` gives sample ``k``."""
    return (FIRST_TICK + np.asarray(k) * (TICKS_HZ / rate_hz)) / TICKS_HZ


def sample_index(t_s: float, rate_hz: float) -> int:
    """The index of the restamped sample at device time ``t_s`` (s)."""
    return int(round((t_s * TICKS_HZ - FIRST_TICK) / (TICKS_HZ / rate_hz)))


def newest_latencies_ms(written_s, frames, skip: int = 0) -> tuple[np.ndarray, dict]:
    """Newest sample -> frame: for each frame that shows a newer sample than every frame before it, the time from
    the write of its newest sample to the frame's end (ms).

    ``written_s``: write time (s) of sample k at index k; ``frames``: (end time s, newest index shown or None) in
    the order drawn; samples before index ``skip`` (the warm-up) are not counted. Returns (latencies in frame
    order, counts): ``frames``, ``new`` (frames counted), ``nothing_new`` (a frame whose newest sample was shown
    before, or that showed none), ``unwritten`` (an index with no write: a bad stamp), ``skipped`` (warm-up) and
    ``not_newest`` (written samples at or after ``skip`` that no frame showed as its newest: older samples of a
    frame, or samples lost)."""
    written = np.asarray(written_s, dtype=np.float64)
    best = -1
    lat = []
    counts = {"frames": 0, "new": 0, "nothing_new": 0, "unwritten": 0, "skipped": 0}
    for t_end, newest in frames:
        counts["frames"] += 1
        if newest is None or newest <= best:
            counts["nothing_new"] += 1
            continue
        best = newest
        if newest < 0 or newest >= len(written) or not np.isfinite(written[newest]):
            counts["unwritten"] += 1
            continue
        if newest < skip:
            counts["skipped"] += 1
            continue
        lat.append((t_end - written[newest]) * 1e3)
        counts["new"] += 1
    counts["not_newest"] = max(0, len(written) - skip - counts["new"])
    return np.asarray(lat, dtype=np.float64), counts


def run_figures(lat_ms: np.ndarray) -> dict:
    """One run's latency figures (ms): median, p99, max and how many."""
    if len(lat_ms) == 0:
        return {"median": None, "p99": None, "max": None, "samples": 0}
    return {"median": round(float(np.median(lat_ms)), 3), "p99": round(float(np.percentile(lat_ms, 99)), 3),
            "max": round(float(np.max(lat_ms)), 3), "samples": int(len(lat_ms))}


def _p99(run: dict) -> float:
    """A run's p99 for ranking; a run that counted nothing ranks worst."""
    return float("inf") if run.get("p99") is None else float(run["p99"])


def sets_summary(sets: list[list[dict]], goal_ms: float | None = None) -> dict:
    """Figures of sets of runs (each run a dict with at least ``p99``, ``median``, ``frame_hz``): every run's p99
    and frame rate in order, per set its worst, and the headline: the worst run of all (highest p99; a run that
    counted nothing is the worst), with the median of the runs' p99 beside it. ``goal_ms``: ``passes`` is whether
    every run's p99 is under it."""
    runs = [r for s in sets for r in s]
    if not runs:
        return {"runs": 0}
    worst = max(runs, key=_p99)
    out = {"worst": dict(worst), "runs": len(runs), "sets": len(sets),
           "p99_each_run": [[r.get("p99") for r in s] for s in sets],
           "frame_hz_each_run": [[r.get("frame_hz") for r in s] for s in sets],
           "worst_p99_each_set": [max((_p99(r) for r in s), default=float("inf")) for s in sets]}
    finite = [r["p99"] for r in runs if r.get("p99") is not None]
    out["p99_median_of_runs"] = round(statistics.median(finite), 3) if finite else None
    medians = [r["median"] for r in runs if r.get("median") is not None]
    out["median_of_runs"] = round(statistics.median(medians), 3) if medians else None
    fps = [r["frame_hz"] for r in runs if r.get("frame_hz") is not None]
    out["frame_hz_worst"] = min(fps) if fps else None
    out["frame_hz_median"] = round(statistics.median(fps), 1) if fps else None
    if goal_ms is not None:
        out["goal_ms"] = goal_ms
        out["passes"] = all(_p99(r) < goal_ms for r in runs)
    return out
