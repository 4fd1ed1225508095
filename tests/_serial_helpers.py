"""Shared pieces of the serial and fault-injection tests: real data as chunks, the offline reference decode, and
waiting on a condition (not a fixed sleep)."""
from __future__ import annotations

import threading
import time
from dataclasses import replace
from functools import lru_cache

from conftest import BUNDLED_LOG
from imurig.drivers.capture import open_capture
from imurig.drivers.recording import read_recording
from imurig.drivers.sample import FLAG_GAP_BEFORE, Sample
from imurig.drivers.xsens import XsensDecoder

FAST_BACKOFF = dict(backoff_initial_s=0.02, backoff_max_s=0.2)


_PARSING = threading.Lock()


def _bundled_reads() -> tuple[tuple[float, bytes], ...]:
    """Every raw read of the bundled log, parsed once per test process (parsing its 169,000 messages takes 1-4 s,
    and dozens of tests, up to 26 in one and from 4 threads at once, feed a part of it to a fake device)."""
    with _PARSING:
        return _parsed_reads()


@lru_cache(maxsize=1)
def _parsed_reads() -> tuple[tuple[float, bytes], ...]:
    return tuple(open_capture(BUNDLED_LOG).chunks)


def broad_chunks(n: int, start: int = 0) -> list[tuple[float, bytes]]:
    """``n`` recorded reads of the bundled BROAD trial 07 recording (≈3 Xsens frames, 16 ms apart), times from 0."""
    chunks = _bundled_reads()[start:start + n]
    t0 = chunks[0][0]
    return [(t - t0, d) for t, d in chunks]


def reference_samples(segments: list[list[tuple[float, bytes]]], sensor_id: str) -> list[Sample]:
    """Decode what reached the port offline, one decoder across connections, flushed between them (a partial frame
    cut by an unplug is lost, as it is live)."""
    decoder = XsensDecoder(sensor_id=sensor_id)
    out: list[Sample] = []
    for segment in segments:
        for _, data in segment:
            out.extend(decoder.feed(data, 0.0))
        out.extend(decoder.flush())
    return out


def without_gap_flag(samples: list[Sample]) -> list[Sample]:
    return [replace(s, flags=s.flags & ~FLAG_GAP_BEFORE) for s in samples]


def wait_until(predicate, timeout_s: float = 10.0, poll_s: float = 0.005) -> bool:
    """Poll ``predicate`` until it is true (True) or ``timeout_s`` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return bool(predicate())


def recorded_bytes(path, port: str) -> list[bytes]:
    """The raw reads of ``port`` in a recording, in order."""
    rec = read_recording(path)
    assert not rec.truncated, rec.describe()
    return [data for _, data in rec.raw[port.strip("/")]]
