"""A source's health: the one status type every sample source returns (serial port, replay), read by the stream
(:class:`imurig.rig.stream.SensorStatus` holds it as it is), the HUD and the ``record`` progress line."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SourceStatus:
    """A snapshot of a source's health. The defaults are a source that has reported nothing yet (or a stand-in
    that reports nothing): connected, every counter 0, no rate."""

    port: str = ""
    connected: bool = True
    bytes_in: int = 0
    reads: int = 0               # reads from the port (a replay: chunks fed)
    samples: int = 0
    queue_dropped: int = 0
    reconnects: int = 0
    gaps: int = 0
    checksum_errors: int = 0
    bytes_skipped: int = 0
    sample_rate_hz: float = math.nan   # over the last ~1 s of samples; NaN before there are two (or not measured)
    last_error: str = ""
    stale: bool = False          # connected, but nothing arrived for ``stale_after_s``
    baud: int | None = None
    protocol: str = ""
    failure: str = ""            # what ended the reader on its own ("decoder xsens raised ...", "tap raised ...")
    recording_error: str = ""    # "recording stopped: <file>: <reason>" once the recorder failed; data go on
    record_paused: bool = False  # reads and samples are not being written (pause_recording)
    rate_changes: int = 0        # host-clocked streams: rate changes seen (``rate_change`` events)
    stopped: bool = False        # stop() was called: not connected because it was closed, not lost

    def summary(self) -> str:
        state = "connected" if self.connected else ("closed" if self.stopped else "disconnected")
        if self.stale:
            state = "stale (no data)"
        if self.failure:
            state = f"stopped ({self.failure})"
        rate = "-" if math.isnan(self.sample_rate_hz) else f"{self.sample_rate_hz:.0f} Hz"
        text = (f"{self.port} {state}: {self.samples} samples ({rate}), {self.bytes_in} bytes in {self.reads} reads, "
                f"{self.checksum_errors} checksum errors, {self.bytes_skipped} bytes skipped, {self.gaps} gaps, "
                f"{self.reconnects} reconnects, {self.queue_dropped} dropped")
        if self.rate_changes:
            text += f", {self.rate_changes} rate changes"
        return text + (f"; {self.recording_error}" if self.recording_error else "")


#: the health of a source that reports none (a test's or the bench's stand-in without a ``status``)
NO_SOURCE_STATUS = SourceStatus()
