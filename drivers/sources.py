"""Sample sources for the rig stream: recordings replayed at their recorded pace, one source per sensor.

Live, a source is :class:`imurig.drivers.serial_source.SerialSource`. For replay, :class:`ReplaySource` puts the same
face (``drain() -> list[Sample]`` once per frame, ``status``: a
:class:`~imurig.drivers.source_status.SourceStatus`) on :class:`imurig.drivers.replay.Replayer`: the
capture's chunks go through the live decoder as a :class:`imurig.drivers.replay.ReplayClock` passes their receive
times, so a stream cannot tell a replay from a port. :class:`Replay` holds the channels of one recording on one
clock (seek, pause and speed act on all of them) with, for each, its device clock mapped to the recording's receive
clock; :func:`open_replay` opens a log that way, decoding each channel once, and serves its rows by the chunks'
receive times (:class:`imurig.drivers.decoded_replay.DecodedReplaySource`: what a ``ReplaySource`` gives, without
the second decode).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from imurig.drivers.capture import Capture, open_capture, open_captures
from imurig.drivers.decoded_replay import ChunkIndex, DecodedReplaySource, clamp_log_time, decode_indexed
from imurig.drivers.clockmap import offline_clock_map
from imurig.drivers.decoder import Decoder
from imurig.drivers.inputs import capture_protocol
from imurig.drivers.ports import default_sensor_id
from imurig.drivers.protocols import make_decoder
from imurig.drivers.recording import is_mcap
from imurig.drivers.replay import ReplayClock, Replayer
from imurig.drivers.sample import Sample, SampleBlock, samples_to_block
from imurig.drivers.source_status import SourceStatus
from imurig.errors import InputError


class ReplaySource:
    """One capture as a source: :meth:`drain` returns what arrived by the clock's log time.

    Parameters
    ----------
    capture : the byte chunks (:func:`imurig.drivers.capture.open_capture`).
    decoder_factory : returns a fresh decoder for the capture's protocol (called again on seek).
    clock : the replay clock (default: real time, speed 1).
    """

    def __init__(self, capture: Capture, decoder_factory: Callable[[], Decoder], clock: ReplayClock | None = None):
        self.clock = clock or ReplayClock()
        self.replayer = Replayer(capture, decoder_factory)
        self.duration_s = self.replayer.duration_s
        self._pending: list[Sample] = []
        self.port = capture.port

    @property
    def position_s(self) -> float:
        """The clock's log time clamped to the capture, s."""
        return clamp_log_time(self.clock.now(), self.duration_s)

    @property
    def finished(self) -> bool:
        return self.replayer.finished

    @property
    def status(self) -> SourceStatus:
        """The replay's health as a port's: its decoder's counters so far (chunks fed as reads); always connected,
        no measured rate."""
        dec = self.replayer.stats
        return SourceStatus(port=self.port, bytes_in=dec.bytes_in, reads=self.replayer.chunks_fed,
                            samples=dec.samples, gaps=dec.gaps, checksum_errors=dec.checksum_errors,
                            bytes_skipped=dec.bytes_skipped)

    def drain(self) -> list[Sample]:
        """Samples whose chunk arrived since the last call (non-blocking)."""
        out = self._pending + self.replayer.samples_until(self.clock.now())
        self._pending = []
        return out

    def seek(self, t_s: float) -> None:
        """Jump to log time ``t_s`` (s): the next drain returns everything from the start up to it."""
        t = min(max(t_s, 0.0), self.duration_s)
        self.clock.seek(t)
        self._pending = self.replayer.seek(t)


@dataclass
class ReplayChannel:
    """One replayed channel: the sensor it drives, its capture and protocol, every sample decoded once up front
    (``block``: for the sample rate, the summary and offline work), the decoder's summary, and its device clock
    mapped to the recording's receive clock (``to_host``, s -> s)."""

    sensor_id: str
    capture: Capture
    protocol: str
    block: SampleBlock
    summary: str
    to_host: Callable[[np.ndarray], np.ndarray]
    index: ChunkIndex                        # where each chunk left the decode (a replay serves the rows by it)


@dataclass
class Replay:
    """Channels of one recording replayed together on one clock (their receive times share an origin).

    ``sources`` maps sensor id -> a :class:`~imurig.drivers.decoded_replay.DecodedReplaySource` over the channel's
    decoded block, served by its chunk index; ``to_host`` sensor id -> device-to-receive-clock map.
    :meth:`seek` moves every channel; ``position_s`` and ``duration_s`` are log times (s).
    """

    channels: dict[str, ReplayChannel]
    clock: ReplayClock
    sources: dict[str, DecodedReplaySource] = field(init=False)

    def __post_init__(self) -> None:
        self.sources = {s: DecodedReplaySource(ch.block, ch.index, ch.capture.port, self.clock)
                        for s, ch in self.channels.items()}

    @property
    def to_host(self) -> dict[str, Callable]:
        return {s: ch.to_host for s, ch in self.channels.items()}

    @property
    def duration_s(self) -> float:
        return max(src.duration_s for src in self.sources.values())

    @property
    def position_s(self) -> float:
        """The clock's log time clamped to the longest capture, s."""
        return clamp_log_time(self.clock.now(), self.duration_s)

    @property
    def finished(self) -> bool:
        return all(src.finished for src in self.sources.values())

    def seek(self, t_s: float) -> None:
        t = min(max(t_s, 0.0), self.duration_s)
        for src in self.sources.values():
            src.seek(t)
        self.clock.seek(t)


def open_replay(path: str | Path, channels: dict[str, str | None] | None = None, protocol: str | None = None,
                clock: ReplayClock | None = None) -> Replay:
    """A recording (or a raw byte capture) ready to replay.

    ``channels`` maps sensor id -> recording port (None: the recording's only port; default: every port, each its
    own sensor id). ``protocol`` overrides what the recording names (needed for a raw capture; ``"auto"`` detects
    it). Every channel is decoded once here, for its sample rate, its clock map and a summary; raises
    :class:`InputError` naming the file and the port when a channel has no protocol or fewer than 2 gyro samples.
    """
    path = Path(path)
    if channels is None or (len(channels) == 1 and next(iter(channels.values())) is None):
        sensor = next(iter(channels)) if channels else None
        if channels is None and path.is_file() and is_mcap(path):
            caps = open_captures(path)
            if len(caps) > 1:
                chosen = {default_sensor_id(c.port): c for c in caps}
                return _replay(path, chosen, protocol, clock)
            captures = {sensor or default_sensor_id(caps[0].port): caps[0]}
        else:
            cap = open_capture(path)
            captures = {sensor or default_sensor_id(cap.port): cap}
        return _replay(path, captures, protocol, clock)
    caps = open_captures(path, list(channels.values()))
    return _replay(path, dict(zip(channels, caps)), protocol, clock)


def _replay(path: Path, captures: dict[str, Capture], protocol: str | None, clock: ReplayClock | None) -> Replay:
    return Replay(decode_channels(path, captures, protocol), clock or ReplayClock())


def decode_channels(path: str | Path, captures: dict[str, Capture], protocol: str | None = None
                    ) -> dict[str, ReplayChannel]:
    """Each capture (sensor id -> its bytes) decoded once: its :class:`ReplayChannel` with the sample block, the
    decoder's summary and the device clock mapped to the receive clock. ``protocol`` as :func:`open_replay`;
    raises :class:`InputError` naming ``path`` and the port when a channel has fewer than 2 gyro samples."""
    out = {}
    for sensor, cap in captures.items():
        name, note = capture_protocol(cap, protocol)
        if note:
            cap.notes.append(note)
        decoder, pairs = make_decoder(name, sensor_id=sensor), []
        samples, index = decode_indexed(cap, decoder, pairs)
        block = samples_to_block(samples)
        if len(block) < 2:
            raise InputError(f"{path}: port {cap.port}: fewer than 2 gyro samples decoded as {name} "
                             f"({decoder.stats.summary()})")
        # no pair: every sample came out at the flush, as a host clock gives a capture of a few reads; host-timed
        # samples are on the receive clock already
        to_host = offline_clock_map(*np.array(pairs, dtype=np.float64).T) if pairs else _receive_clock
        out[sensor] = ReplayChannel(sensor, cap, name, block, decoder.stats.summary(), to_host, index)
    return out


def _receive_clock(t_s):
    """The identity map of times already on the receive clock (s)."""
    return np.asarray(t_s, dtype=np.float64)
