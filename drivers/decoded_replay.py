"""A replayed channel served from its samples decoded once, as the live decoder gave them chunk by chunk.

Opening a replay decodes every channel once (:func:`imurig.drivers.sources.decode_channels`: the sample block, the
rate, the clock map). :func:`decode_indexed` does that pass and notes, after each chunk, how many rows of the block
it had completed and the decoder's counters; :class:`DecodedReplaySource` then hands out the rows of the chunks
received by the replay clock's log time, with the counters as they stood after the last of them. That is what
:class:`imurig.drivers.sources.ReplaySource` gives by feeding each chunk to a fresh decoder as the clock passes it
(the same chunks, in the same order, through the same decoder: the same samples), without decoding the recording a
second time or making a ``Sample`` per row and stacking them again: ~15 % of each frame of the bundled 16-IMU
replay (py-spy).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imurig.drivers.capture import Capture, decode_capture
from imurig.drivers.decoder import Decoder
from imurig.drivers.sample import Sample, SampleBlock, block_to_samples
from imurig.drivers.source_status import SourceStatus

#: the decoder counters noted after each chunk, in :attr:`ChunkIndex.stats`' columns
STAT_FIELDS = ("bytes_in", "samples", "gaps", "checksum_errors", "bytes_skipped")


@dataclass
class ChunkIndex:
    """Where each chunk of a capture left its decode: ``times`` (n,) the chunks' receive times (s, log time);
    ``ends`` (n,) the rows of the sample block complete after each chunk; ``stats`` (n + 1, 5) the decoder's
    counters (:data:`STAT_FIELDS`) after each chunk, and last after the flush; ``rows`` the block's length (the
    flush's samples included)."""

    times: np.ndarray
    ends: np.ndarray
    stats: np.ndarray
    rows: int


def decode_indexed(capture: Capture, decoder: Decoder, pairs: list[tuple[float, float]] | None = None
                   ) -> tuple[list[Sample], ChunkIndex]:
    """:func:`imurig.drivers.capture.decode_capture` (``pairs`` likewise): all samples, and the
    :class:`ChunkIndex` of the pass (rows count the samples with gyro: those the sample block keeps)."""
    rows, ends, stats = 0, [], []

    def note(new: list[Sample]) -> None:
        nonlocal rows
        rows += sum(1 for s in new if s.gyro_rad_s is not None)
        ends.append(rows)
        stats.append(_counters(decoder))

    samples = decode_capture(capture, decoder, pairs, after_chunk=note)
    times = np.array([t for t, _ in capture.chunks], dtype=np.float64)
    return samples, ChunkIndex(times, np.array(ends[:-1], dtype=np.int64),
                               np.array(stats, dtype=np.int64).reshape(-1, len(STAT_FIELDS)), rows)


def clamp_log_time(now_s: float, duration_s: float) -> float:
    """A clock's log time within [0, duration_s] (an unpaced clock, at +inf, is at the end)."""
    return duration_s if math.isinf(now_s) else min(max(now_s, 0.0), duration_s)


def _counters(decoder: Decoder) -> tuple[int, ...]:
    st = decoder.stats
    return tuple(getattr(st, name) for name in STAT_FIELDS)


class DecodedReplaySource:
    """One channel of a replay as a source (``drain_block``, ``drain``, ``status``, ``seek``, as
    :class:`imurig.drivers.sources.ReplaySource`): the rows of ``block`` whose chunks arrived by ``clock``'s log
    time, from the ``index`` of the pass that decoded it (:func:`decode_indexed`). ``port``: the capture's."""

    def __init__(self, block: SampleBlock, index: ChunkIndex, port: str, clock) -> None:
        if len(block) != index.rows:
            raise ValueError(f"port {port}: the block has {len(block)} rows, its chunk index {index.rows}")
        self.block = block
        self.index = index
        self.port = port
        self.clock = clock
        self.duration_s = float(index.times[-1]) if len(index.times) else 0.0
        self._chunks = 0          # chunks whose rows are due (the live decoder would have been fed them)
        self._flushed = False
        self._handed = 0          # rows handed out so far

    @property
    def chunks_fed(self) -> int:
        return self._chunks

    @property
    def finished(self) -> bool:
        """Every chunk's rows are due and the decoder's flush too."""
        return self._flushed

    @property
    def position_s(self) -> float:
        """The clock's log time clamped to the capture, s."""
        return clamp_log_time(self.clock.now(), self.duration_s)

    @property
    def status(self) -> SourceStatus:
        """The replay's health as a port's: the decoder's counters after the chunks due so far (chunks as reads);
        always connected, no measured rate."""
        row = len(self.index.times) if self._flushed else self._chunks - 1
        counts = dict(zip(STAT_FIELDS, (int(v) for v in self.index.stats[row]))) if row >= 0 else {}
        return SourceStatus(port=self.port, reads=self._chunks, **counts)

    def _due_rows(self, t_s: float) -> int:
        """Move on to log time ``t_s`` (never back: :meth:`seek` goes back); the rows complete by then."""
        index = self.index
        self._chunks = max(self._chunks, int(np.searchsorted(index.times, t_s, side="right")))
        if self._chunks == len(index.times) and t_s >= self.duration_s:
            self._flushed = True
        if self._flushed:
            return index.rows
        return int(index.ends[self._chunks - 1]) if self._chunks else 0

    def drain_block(self) -> SampleBlock:
        """The rows whose chunk arrived since the last call (views of the block), as one block."""
        end = max(self._due_rows(self.clock.now()), self._handed)
        out = self.block.rows(self._handed, end)
        self._handed = end
        return out

    def drain(self) -> list[Sample]:
        """:meth:`drain_block` as samples."""
        return block_to_samples(self.drain_block())

    def seek(self, t_s: float) -> None:
        """Jump to log time ``t_s`` (s): the next drain returns every row from the start up to it."""
        t = min(max(t_s, 0.0), self.duration_s)
        self.clock.seek(t)
        self._chunks, self._flushed, self._handed = 0, False, 0
        self._due_rows(t)
