"""Sample sources the view can drain once per frame: anything with ``drain() -> list[Sample]`` and ``status``.

Live, that is ``drivers.serial_source.SerialSource``. For replay, :class:`ReplaySource` puts the same face on
``drivers.replay.Replayer`` (the capture's chunks through the live decoder, released as a
``drivers.replay.ReplayClock`` passes their receive times), so the view loop cannot tell a replay from a port.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

from drivers.capture import Capture, clock_pairs
from drivers.decoder import Decoder
from drivers.replay import ReplayClock, Replayer
from drivers.sample import Sample


@dataclass
class ReplayStatus:
    """A replay's health, with the field names of ``drivers.serial_source.SourceStatus`` that the HUD prints."""

    port: str = ""
    connected: bool = True
    bytes_in: int = 0
    samples: int = 0
    queue_dropped: int = 0
    reconnects: int = 0
    gaps: int = 0
    checksum_errors: int = 0
    bytes_skipped: int = 0
    last_error: str = ""


class SampleSource(Protocol):
    """What the view needs: a non-blocking ``drain()`` called once per frame on the GUI thread, and ``status``."""

    status: object

    def drain(self) -> list[Sample]: ...


class ReplaySource:
    """A recording as a source: :meth:`drain` returns what arrived by the clock's log time.

    Parameters
    ----------
    capture : the byte chunks (``drivers.capture.open_capture``).
    decoder_factory : returns a fresh decoder for the capture's protocol (called again on seek).
    clock : the replay clock (default: real time, speed 1).
    """

    def __init__(self, capture: Capture, decoder_factory: Callable[[], Decoder], clock: ReplayClock | None = None):
        self.clock = clock or ReplayClock()
        self.replayer = Replayer(capture, decoder_factory)
        self.duration_s = self.replayer.duration_s
        self._pending: list[Sample] = []
        self.status = ReplayStatus(port=capture.port)

    @property
    def position_s(self) -> float:
        """The clock's log time clamped to the capture, s."""
        now = self.clock.now()
        return self.duration_s if math.isinf(now) else min(max(now, 0.0), self.duration_s)

    @property
    def finished(self) -> bool:
        return self.replayer.finished

    def drain(self) -> list[Sample]:
        """Samples whose chunk arrived since the last call (non-blocking)."""
        out = self._pending + self.replayer.samples_until(self.clock.now())
        self._pending = []
        st, dec = self.status, self.replayer.stats
        st.bytes_in, st.samples, st.gaps = dec.bytes_in, dec.samples, dec.gaps
        st.checksum_errors, st.bytes_skipped = dec.checksum_errors, dec.bytes_skipped
        return out

    def seek(self, t_s: float) -> None:
        """Jump to log time ``t_s`` (s): the next drain returns everything from the start up to it (the view
        clears its trail and integrates the whole history again, so backward seeks are exact)."""
        t = min(max(t_s, 0.0), self.duration_s)
        self.clock.seek(t)
        self._pending = self.replayer.seek(t)


class MultiSource:
    """Several sources (one sensor each) as one: :meth:`drain` returns what every source has, ``statuses`` lists
    their health for the HUD, and :meth:`host_time` puts each sensor's device times on the host clock.

    Parameters
    ----------
    sources : dict
        sensor id -> a source whose samples carry that id (``SerialSource``, :class:`ReplaySource`).
    to_host : dict, optional
        sensor id -> a function from device times to host times (s); default: the source's
        ``clock_map.to_host`` (a live ``SerialSource``).
    """

    def __init__(self, sources: dict[str, object], to_host: dict[str, Callable] | None = None) -> None:
        if not sources:
            raise ValueError("MultiSource needs at least one source")
        self.sources = dict(sources)
        self._to_host = dict(to_host) if to_host is not None else {
            sid: src.clock_map.to_host for sid, src in self.sources.items()}

    @property
    def status(self):
        """The first source's status (one-source code paths); the HUD prints :attr:`statuses`."""
        return next(iter(self.sources.values())).status

    @property
    def statuses(self) -> list:
        return [src.status for src in self.sources.values()]

    def drain(self) -> list[Sample]:
        out: list[Sample] = []
        for src in self.sources.values():
            out.extend(src.drain())
        return out

    def host_time(self, sensor_id: str, t_device_s):
        """Host-clock time(s), s, of a sensor's device time(s)."""
        return self._to_host[sensor_id](t_device_s)


class MultiReplaySource(MultiSource):
    """Several raw channels of one recording replayed together on one clock (their receive times share an origin:
    ``drivers.capture.open_captures``). Each channel's device clock is mapped to the receive clock from the whole
    recording (``drivers.clockmap.offline_clock_map``), so the sensors are posed at matching times.

    ``channels`` maps sensor id -> (capture, decoder factory); ``to_host`` (sensor id -> device-to-host time
    function) may be given when the caller has already decoded the channels, else each is decoded once for it.
    """

    def __init__(self, channels: dict[str, tuple[Capture, Callable[[], Decoder]]],
                 clock: ReplayClock | None = None, to_host: dict[str, Callable] | None = None) -> None:
        from drivers.clockmap import offline_clock_map

        self.clock = clock or ReplayClock()
        sources, to_host = {}, dict(to_host or {})
        for sid, (capture, factory) in channels.items():
            sources[sid] = ReplaySource(capture, factory, self.clock)
            if sid not in to_host:
                t_dev, t_host = clock_pairs(capture, factory())
                if not len(t_dev):
                    raise ValueError(f"{capture.path}: port {capture.port} has no samples to replay")
                to_host[sid] = offline_clock_map(t_dev, t_host)
        super().__init__(sources, to_host)
        self.duration_s = max(src.duration_s for src in sources.values())

    position_s = ReplaySource.position_s

    @property
    def finished(self) -> bool:
        return all(src.finished for src in self.sources.values())

    def seek(self, t_s: float) -> None:
        t = min(max(t_s, 0.0), self.duration_s)
        for src in self.sources.values():
            src.seek(t)
        self.clock.seek(t)
