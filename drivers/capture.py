"""Inputs that hold bytes: MCAP recordings and plain raw captures, as (receive time, bytes) chunks."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from imurig.drivers.decoder import Decoder
from imurig.drivers.recording import Recording, is_mcap, read_recording
from imurig.drivers.sample import Sample
from imurig.errors import InputError

#: A plain capture has no receive times; pace it as a 115200-baud 8N1 line would (10 bits a byte).
SYNTHETIC_BAUD = 115200
SYNTHETIC_CHUNK_BYTES = 256


@dataclass
class Capture:
    """The byte chunks of one port. ``chunks`` holds ``(rx_time_s, data)``, times from the start of the capture."""

    path: Path
    port: str
    chunks: list[tuple[float, bytes]]
    synthetic_times: bool
    recording: Recording | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def n_bytes(self) -> int:
        return sum(len(c) for _, c in self.chunks)

    def head(self, n_bytes: int) -> bytes:
        """The first ``n_bytes`` bytes of the port (fewer if it holds fewer), e.g. for ``drivers.detect``."""
        out = bytearray()
        for _, data in self.chunks:
            out += data
            if len(out) >= n_bytes:
                break
        return bytes(out[:n_bytes])


def open_capture(path: str | Path, port: str | None = None, baud: int = SYNTHETIC_BAUD,
                 chunk_bytes: int = SYNTHETIC_CHUNK_BYTES) -> Capture:
    """Read a recording (one raw channel, or ``port``) or a plain byte file into chunks.

    A plain file gets synthetic receive times: ``chunk_bytes`` a read, each arriving when a ``baud`` 8N1 line
    (10 bits a byte) would have delivered its first byte. Raises :class:`InputError` naming the file when it is
    missing, empty or has no such port.
    """
    for name, value in (("baud", baud), ("chunk_bytes", chunk_bytes)):
        if value <= 0:
            raise InputError(f"{name} must be > 0, got {value}", param=name)
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if is_mcap(path):
        rec = read_recording(path, keep_decoded=False)
        _require_raw(rec, path)
        if port is None:
            if len(rec.raw) > 1:
                raise InputError(f"{path}: recording has several ports ({', '.join(rec.raw)}); choose one as port",
                                 param="port")
            port = next(iter(rec.raw))
        port = find_channel(rec, port, path)
        raw = rec.raw[port]
        t0 = raw[0][0] if raw else 0
        chunks = [((t - t0) * 1e-9, data) for t, data in raw]
        return Capture(path, port, chunks, synthetic_times=False, recording=rec, notes=rec.report_lines())
    data = path.read_bytes()
    if not data:
        raise InputError(f"{path}: file is empty")
    chunks = [(i * 10.0 / baud, data[i:i + chunk_bytes]) for i in range(0, len(data), chunk_bytes)]
    return Capture(path, port or path.stem, chunks, synthetic_times=True)


def find_channel(rec: Recording, port: str, path: str | Path) -> str:
    """The recording's raw channel for a port name as a user writes it: exact, without the leading ``/``
    (``/dev/ttyUSB0`` is recorded as ``dev/ttyUSB0``), or the one channel with that file name (``ttyUSB0``)."""
    for candidate in (port, port.strip("/")):
        if candidate in rec.raw:
            return candidate
    tails = [n for n in rec.raw if n.rsplit("/", 1)[-1] == port.strip("/").rsplit("/", 1)[-1]]
    if len(tails) == 1:
        return tails[0]
    raise InputError(f"{path}: no port {port!r} in the recording; it has {', '.join(rec.raw)}", param="port")


def open_captures(path: str | Path, ports: list[str] | None = None) -> list[Capture]:
    """Several raw channels of one recording (``ports``, default all), their times from one origin: the first
    read of any of them, so that their receive times stay comparable (one replay clock drives them all)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if not is_mcap(path):
        raise InputError(f"{path}: not an .mcap recording; a raw byte capture holds one port")
    rec = read_recording(path, keep_decoded=False)
    _require_raw(rec, path)
    ports = list(rec.raw) if ports is None else [find_channel(rec, p, path) for p in ports]
    firsts = [rec.raw[p][0][0] for p in ports if rec.raw[p]]
    t0 = min(firsts) if firsts else 0
    notes = rec.report_lines()
    return [Capture(path, p, [((t - t0) * 1e-9, data) for t, data in rec.raw[p]], synthetic_times=False,
                    recording=rec, notes=notes) for p in ports]


def _require_raw(rec: Recording, path: Path) -> None:
    """An :class:`InputError` for a recording without raw reads, saying where it is damaged when it is."""
    if rec.raw:
        return
    if rec.damaged:
        raise InputError(f"{path}: the recording is damaged and no raw read could be recovered: "
                         f"{rec.damage_text()}")
    raise InputError(f"{path}: recording has no raw byte channel (/raw/<port>)")


def channel_protocols(rec: Recording) -> dict[str, str]:
    """The protocol of each raw channel that names one, by :meth:`Recording.protocol_for` (the one place that
    reads it). Kept for ``imurig replay`` until it asks ``rec.protocol_for(port)`` itself."""
    named = {channel: rec.protocol_for(channel) for channel in rec.raw}
    return {channel: protocol for channel, protocol in named.items() if protocol}


def clock_pairs(capture: Capture, decoder: Decoder) -> tuple[np.ndarray, np.ndarray]:
    """For every read that completed a sample: (device time of its newest sample, the read's receive time), s.
    What ``drivers.clockmap`` needs to put the device clock on the receive clock."""
    pairs: list[tuple[float, float]] = []
    decode_capture(capture, decoder, pairs)
    arr = np.array(pairs, dtype=np.float64).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


def decode_capture(capture: Capture, decoder: Decoder, pairs: list[tuple[float, float]] | None = None,
                   after_chunk: Callable[[list[Sample]], None] | None = None) -> list[Sample]:
    """Feed every chunk through ``decoder`` in order, then flush it; return all samples. With ``pairs`` (a list),
    also append (device time of the newest sample, receive time) for each read that completed a sample (see
    :func:`clock_pairs`), in the same pass. ``after_chunk(new)`` is called with each chunk's samples after the
    chunk, and with the flush's last."""
    samples: list[Sample] = []
    for rx_time_s, data in capture.chunks:
        new = decoder.feed(data, rx_time_s)
        if new:
            samples.extend(new)
            if pairs is not None:
                pairs.append((new[-1].t_s, rx_time_s))
        if after_chunk is not None:
            after_chunk(new)
    flushed = decoder.flush()
    samples.extend(flushed)
    if after_chunk is not None:
        after_chunk(flushed)
    return samples
