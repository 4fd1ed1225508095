"""Xsens MTi Xbus messages and MTData2 payloads (sans-I/O).

Xbus: ``FA | BID | MID | LEN | [LEN == 0xFF: u16 BE extended length] | DATA | CS`` with
``(BID + MID + LEN(+ext) + DATA + CS) & 0xFF == 0``. MTData2 (MID 0x36) is a TLV list ``XDI u16 | SIZE u8 | DATA``,
all big-endian. The XDI's low bits give the number format (float32, FP12.20, FP16.32, float64) and the frame.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field, replace

import numpy as np

from imurig import quat

from imurig.drivers.decoder import Decoder, Unwrapper, unwrap_run
from imurig.drivers.sample import (FLAG_GAP_BEFORE, FLAG_HOST_TIME, FLAG_SATURATED, Sample, SampleBlock,
                                   SampleParts, trusted_block)

PREAMBLE = 0xFA
MID_MTDATA2 = 0x36
MAX_PAYLOAD_BYTES = 2048          # Xbus extended length limit (MT Low-Level Communication Protocol)
SAMPLE_TIME_FINE_HZ = 10_000.0    # SampleTimeFine ticks
SAMPLE_TIME_FINE_WRAP = 1 << 32
PACKET_COUNTER_WRAP = 1 << 16

# XDI data identifiers, format/frame bits masked off (xdi & 0xFFF0).
XDI_TEMPERATURE = 0x0810
XDI_PACKET_COUNTER = 0x1020
XDI_SAMPLE_TIME_FINE = 0x1060
XDI_QUATERNION = 0x2010
XDI_ROTATION_MATRIX = 0x2020
XDI_EULER_ANGLES = 0x2030
XDI_BARO_PRESSURE = 0x3010
XDI_DELTA_V = 0x4010
XDI_ACCELERATION = 0x4020
XDI_FREE_ACCELERATION = 0x4030
XDI_RATE_OF_TURN = 0x8020
XDI_DELTA_Q = 0x8030
XDI_MAGNETIC_FIELD = 0xC020
XDI_STATUS_WORD = 0xE020

# StatusWord clipping bits (ClipAccX..ClipMagZ = bits 8..16, "clipping indication" = bit 19).
STATUS_CLIPPING_MASK = (0x1FF << 8) | (1 << 19)

_FORMAT_FLOAT32, _FORMAT_FP1220, _FORMAT_FP1632, _FORMAT_FLOAT64 = 0, 1, 2, 3
_ELEMENT_BYTES = {_FORMAT_FLOAT32: 4, _FORMAT_FP1220: 4, _FORMAT_FP1632: 6, _FORMAT_FLOAT64: 8}


def checksum_ok(message: bytes | bytearray | memoryview) -> bool:
    """True if a whole Xbus message (preamble included) has a valid checksum."""
    return sum(message[1:]) & 0xFF == 0


def build_message(mid: int, data: bytes = b"", bid: int = 0xFF) -> bytes:
    """Encode an Xbus message (used for device commands and to synthesise test streams)."""
    if len(data) >= 0xFF:
        header = bytes([bid, mid, 0xFF]) + struct.pack(">H", len(data))
    else:
        header = bytes([bid, mid, len(data)])
    body = header + data
    return bytes([PREAMBLE]) + body + bytes([(-sum(body)) & 0xFF])


GO_TO_CONFIG = build_message(0x30)
GO_TO_MEASUREMENT = build_message(0x10)


def decode_reals(data: bytes | memoryview, fmt: int) -> tuple[float, ...]:
    """Decode the big-endian real numbers of one MTData2 item in number format ``fmt`` (XDI & 0x3)."""
    if fmt == _FORMAT_FLOAT32:
        return struct.unpack(f">{len(data) // 4}f", data[: len(data) // 4 * 4])
    if fmt == _FORMAT_FLOAT64:
        return struct.unpack(f">{len(data) // 8}d", data[: len(data) // 8 * 8])
    if fmt == _FORMAT_FP1220:
        return tuple(v / 1048576.0 for v in struct.unpack(f">{len(data) // 4}i", data[: len(data) // 4 * 4]))
    # FP16.32: 32-bit fraction first, then the signed 16-bit integer part.
    out = []
    for i in range(0, len(data) - 5, 6):
        fraction, integer = struct.unpack_from(">Ih", data, i)
        out.append(integer + fraction / 4294967296.0)
    return tuple(out)


@dataclass
class MTData2:
    """The items of one MTData2 message, decoded (SI units; Xsens frame as configured, ENU by default)."""

    items: dict[int, object] = field(default_factory=dict)   # xdi & 0xFFF0 -> value
    frame_bits: int = 0                                      # xdi & 0x000C of the orientation items
    malformed: bool = False                                  # an item ran past the end of the payload


_SCALAR_KEYS = {XDI_PACKET_COUNTER: (2, "H"), XDI_SAMPLE_TIME_FINE: (4, "I"), XDI_STATUS_WORD: (4, "I"),
                XDI_BARO_PRESSURE: (4, "I")}
_REAL_KEYS = frozenset((XDI_QUATERNION, XDI_ROTATION_MATRIX, XDI_EULER_ANGLES, XDI_DELTA_V, XDI_ACCELERATION,
                        XDI_FREE_ACCELERATION, XDI_RATE_OF_TURN, XDI_DELTA_Q, XDI_MAGNETIC_FIELD, XDI_TEMPERATURE))
_ORIENTATION_KEYS = frozenset((XDI_QUATERNION, XDI_ROTATION_MATRIX, XDI_EULER_ANGLES))
#: item headers of an MTData2 payload -> (one struct for all its values, [(key, number of values, or None for a
#: scalar)], frame bits), or None when the payload needs the item-by-item parse (raw items, FP16.32, FP12.20, sizes
#: that do not divide): a device sends one layout, so that decision is made once per layout too
_LAYOUTS: dict[bytes, tuple | None] = {}
_MAX_LAYOUTS = 64


def _layout(signature: bytes) -> tuple | None:
    """The struct of a payload whose item headers (3 bytes each, in order) are ``signature``, if it has one."""
    fmt, fields, frame_bits = [">"], [], 0
    for i in range(0, len(signature), 3):
        xdi = (signature[i] << 8) | signature[i + 1]
        size = signature[i + 2]
        key = xdi & 0xFFF0
        fmt.append("3x")
        if key in _SCALAR_KEYS and size == _SCALAR_KEYS[key][0]:
            fmt.append(_SCALAR_KEYS[key][1])
            fields.append((key, None))
        elif key in _REAL_KEYS and xdi & 0x3 in (_FORMAT_FLOAT32, _FORMAT_FLOAT64) \
                and size % _ELEMENT_BYTES[xdi & 0x3] == 0:
            count = size // _ELEMENT_BYTES[xdi & 0x3]
            fmt.append(f"{count}{'f' if xdi & 0x3 == _FORMAT_FLOAT32 else 'd'}")
            fields.append((key, count))
            if key in _ORIENTATION_KEYS:
                frame_bits = xdi & 0x000C
        else:
            return None
    return struct.Struct("".join(fmt)), fields, frame_bits


def parse_mtdata2(payload: bytes | memoryview) -> MTData2:
    """Parse an MTData2 payload by its TLV structure (never by fixed offsets: the output set is configurable).

    A device sends the same items message after message, so the layout of a payload (its item headers) is looked
    up once and its values then come out of one ``struct.unpack_from``; a payload the layout cannot hold (raw
    items, fixed-point numbers, a malformed end) takes the item-by-item parse."""
    pos, end = 0, len(payload)
    heads = []
    while pos + 3 <= end:
        heads.append(payload[pos:pos + 3])
        pos += 3 + payload[pos + 2]
    if pos == end and heads:
        signature = b"".join(heads)
        layout = _LAYOUTS.get(signature, False)
        if layout is False:
            layout = _layout(signature)
            if len(_LAYOUTS) < _MAX_LAYOUTS:
                _LAYOUTS[signature] = layout
        if layout is not None:
            unpacker, fields, frame_bits = layout
            values = unpacker.unpack_from(payload)
            out = MTData2(frame_bits=frame_bits)
            items = out.items
            i = 0
            for key, count in fields:
                if count is None:                 # a scalar
                    items[key] = values[i]
                    i += 1
                else:                             # a real-valued item: a tuple, empty for a size-0 item
                    items[key] = values[i:i + count]
                    i += count
            return out
    return _parse_items(payload)


def _parse_items(payload: bytes | memoryview) -> MTData2:
    out = MTData2()
    pos, end = 0, len(payload)
    while pos + 3 <= end:
        xdi = (payload[pos] << 8) | payload[pos + 1]
        size = payload[pos + 2]
        pos += 3
        if pos + size > end:
            out.malformed = True
            break
        data = payload[pos:pos + size]
        pos += size
        key = xdi & 0xFFF0
        if key in _SCALAR_KEYS and size == _SCALAR_KEYS[key][0]:
            out.items[key] = struct.unpack(">" + _SCALAR_KEYS[key][1], data)[0]
        elif key in _REAL_KEYS:
            fmt = xdi & 0x3
            if size % _ELEMENT_BYTES[fmt]:
                out.malformed = True
                continue
            out.items[key] = decode_reals(data, fmt)
            if key in _ORIENTATION_KEYS:
                out.frame_bits = xdi & 0x000C
        else:
            out.items.setdefault(key, bytes(data))   # kept raw: unknown or not used here
    if pos != end:
        out.malformed = True
    return out


def _matrices_to_quats(samples: list[Sample], pending: list[tuple[int, tuple[float, ...]]]) -> None:
    """Give ``samples[i]`` the orientation of its RotationMatrix (column-major a..i), for every ``(i, m9)`` of
    ``pending``: one vectorised conversion for the whole read (scipy's sign, as the decoder has always emitted)."""
    if not pending:
        return
    rows, m9 = zip(*pending)
    # column-major on the wire: a..i are R[0,0], R[1,0], R[2,0], R[0,1], ...; transposing the row-major reshape
    matrices = np.array(m9, dtype=np.float64).reshape(-1, 3, 3).transpose(0, 2, 1)
    for i, q in zip(rows, quat.from_matrix(matrices, canonical_sign=False).tolist()):
        samples[i] = replace(samples[i], quat_wxyz=tuple(q))


#: the frame (header, payload, checksum) of a run's first message -> how to read a run of messages like it at once
#: (:class:`_RunLayout`), or None when it takes the message-by-message path; one entry per layout a device sends
_RUN_LAYOUTS: dict[bytes, "_RunLayout | None"] = {}
#: the fewest messages read as a run. A run costs a fixed ~15 numpy calls (~25 µs on this project's 2-core VM), the
#: message-by-message parse ~10 µs a message: from two messages on the run is cheaper, and a live read of a
#: read loop holds ~8 (simulated 1 kHz MTi's, reads of 6-10 messages: 8.5 -> 3.5 µs a sample with runs from 2 on
#: instead of from 8)
RUN_MIN = 2
#: the sample fields a run gives its block, by XDI: (block column, values per sample)
_RUN_COLUMNS = {XDI_RATE_OF_TURN: ("gyro_rad_s", 3), XDI_ACCELERATION: ("accel_m_s2", 3),
                XDI_MAGNETIC_FIELD: ("mag", 3), XDI_QUATERNION: ("quat_wxyz", 4), XDI_DELTA_Q: ("delta_q_wxyz", 4)}


@dataclass(frozen=True)
class _RunLayout:
    """A fixed MTData2 message layout read for many messages at once: ``dtype`` (numpy, big-endian, the whole
    message), the byte ``fixed`` columns every message of the run repeats (header and item headers), and per
    field its dtype name."""

    size: int
    dtype: np.dtype
    fixed: np.ndarray
    template: np.ndarray    # the bytes every message of the layout has at ``fixed``
    fields: dict
    columns: tuple = ()                   # (block column, dtype field) of each sample field the layout holds
    head: bytes = b""                     # the 4 header bytes every message of the layout starts with
    mag_unit: str = ""                    # "au" when it holds the magnetic field
    _at: dict = field(default_factory=dict)

    def at(self, count: int) -> tuple[np.ndarray, np.ndarray, bytes]:
        """For ``count`` messages one after another: where each starts, where their ``fixed`` bytes are (flat
        indices), and the bytes expected there (preambles first: ``count`` times the preamble, then the rest of
        the template; ``fixed`` begins with every message's byte 0 in the same order)."""
        got = self._at.get(count)
        if got is None:
            starts = np.arange(count, dtype=np.intp) * self.size
            rest = (starts[:, None] + self.fixed[1:]).ravel()
            got = (starts, np.concatenate([starts, rest]),
                   bytes([PREAMBLE]) * count + self.template[1:].tobytes() * count)
            if len(self._at) < 256:
                self._at[count] = got
        return got


def _cached_run_layout(head: bytes, payload: bytes) -> "_RunLayout | None":
    """:func:`_run_layout`, looked up by the header and item headers (one entry per layout a device sends)."""
    pos, heads = 0, bytearray()
    while pos + 3 <= len(payload):
        heads += payload[pos:pos + 3]
        pos += 3 + payload[pos + 2]
    key = head + bytes(heads)
    layout = _RUN_LAYOUTS.get(key, False)
    if layout is False:
        layout = _run_layout(head, payload)
        if len(_RUN_LAYOUTS) < _MAX_LAYOUTS:
            _RUN_LAYOUTS[key] = layout
    return layout


def _run_layout(head: bytes, payload: bytes) -> _RunLayout | None:
    """How to read messages with this 4-byte header and this payload's item headers as a run, or None: only an
    MTData2 message whose items are all fixed numbers (:func:`_layout`), with SampleTimeFine (device time: no host
    clock) and a 3-value rate of turn, each sample field at its width, and no RotationMatrix (converted apart)."""
    pos, heads = 0, []
    while pos + 3 <= len(payload):
        heads.append(payload[pos:pos + 3])
        pos += 3 + payload[pos + 2]
    if pos != len(payload) or not heads or _layout(b"".join(heads)) is None:
        return None
    names, fixed, fields = [("head", "u1", (4,))], [0, 1, 2, 3], {}
    offset = 4
    for i, item in enumerate(heads):
        xdi, size = (item[0] << 8) | item[1], item[2]
        key = xdi & 0xFFF0
        names.append((f"h{i}", "u1", (3,)))
        fixed += [offset, offset + 1, offset + 2]
        offset += 3
        if key in _SCALAR_KEYS:
            names.append((f"v{i}", ">u2" if size == 2 else ">u4"))
            count = None
        else:
            width = _ELEMENT_BYTES[xdi & 0x3]
            count = size // width
            names.append((f"v{i}", ">f4" if width == 4 else ">f8", (count,)))
        offset += size
        if key == XDI_ROTATION_MATRIX or (key in _RUN_COLUMNS and count != _RUN_COLUMNS[key][1]):
            return None
        fields[key] = f"v{i}"          # a repeated item: the last one, as the message-by-message parse keeps
    names.append(("checksum", "u1"))
    if XDI_SAMPLE_TIME_FINE not in fields or XDI_RATE_OF_TURN not in fields:
        return None
    dtype = np.dtype(names)
    fixed = np.array(fixed)
    message = np.frombuffer(head + payload, dtype=np.uint8)
    template = message[fixed].copy()
    columns = tuple((name, fields[xdi]) for xdi, (name, _) in _RUN_COLUMNS.items() if xdi in fields)
    return _RunLayout(dtype.itemsize, dtype, fixed, template, fields, columns, bytes(head),
                      "au" if XDI_MAGNETIC_FIELD in fields else "")


class XsensDecoder(Decoder):
    """Incremental Xbus scanner: emits one :class:`Sample` per MTData2 message.

    Non-MTData2 messages (acks, configuration replies) are counted in ``stats.frames`` and kept in
    ``self.messages`` (MID, data) up to a small bound, for device set-up code. A failed checksum restarts the scan at
    the byte after the preamble, so a corrupt or fake header never hides the message behind it.
    """

    protocol = "xsens"
    detect_preference = 10          # a checksum over every message
    start_command = GO_TO_MEASUREMENT   # an MTi may wait in config mode after power-up
    MAX_KEPT_MESSAGES = 64

    def __init__(self, sensor_id: str = "imu") -> None:
        super().__init__(sensor_id)
        self._buffer = bytearray()
        self._time_fine = Unwrapper(SAMPLE_TIME_FINE_WRAP)
        self._counter = Unwrapper(PACKET_COUNTER_WRAP)
        self._have_counter = False
        self._have_time = False
        self.messages: list[tuple[int, bytes]] = []
        self._last_rx: float | None = None
        #: read runs of messages of one layout at once (:meth:`_run`); False: message by message (the path the
        #: tests hold the runs to)
        self.runs = True
        self._last_run_layout: _RunLayout | None = None

    def feed(self, data: bytes, rx_time_s: float | None = None) -> list[Sample]:
        return SampleParts(self._feed(data, rx_time_s)).samples()

    def feed_parts(self, data: bytes, rx_time_s: float | None = None) -> SampleParts:
        """:meth:`feed`'s samples with each run of messages of one layout as a block (no :class:`Sample` per
        message). A read whose samples are all host-timed (no SampleTimeFine: never a run) goes through the host
        clock as :meth:`feed` does."""
        if type(self).feed is not XsensDecoder.feed:        # a subclass's own feed is what it is fed through
            return SampleParts(self.feed(data, rx_time_s))
        before = self.stats.samples
        parts = self._feed(data, rx_time_s)
        self._last_feed_rx_s = rx_time_s
        if parts and isinstance(parts[0], Sample) and \
                all(isinstance(p, Sample) and p.flags & FLAG_HOST_TIME for p in parts):
            return SampleParts(self._host_timed(parts, rx_time_s, flushing=False))
        return SampleParts(parts, self.stats.samples - before)

    def _feed(self, data: bytes, rx_time_s: float | None) -> list:
        self.stats.bytes_in += len(data)
        self._last_rx = rx_time_s
        if self._buffer:
            self._buffer += data
            return self._scan(rx_time_s, final=False)
        # nothing held from the last read (the usual live read: whole frames): scan the read itself, keep its tail
        data = data if type(data) is bytes else bytes(data)
        layout = self._last_run_layout
        if layout is not None and self.runs and len(data) >= RUN_MIN * layout.size and \
                data.startswith(layout.head):
            # the usual read of a live port: messages of the layout of the last run, from its first byte
            run = self._run(data, 0, layout.size)
            if run is not None:
                done = len(run)
                if done * layout.size == len(data):
                    self.stats.samples += done
                    return [run]
                return self._scan(rx_time_s, final=False, buf=data, start=done * layout.size, parts=[run])
        return self._scan(rx_time_s, final=False, buf=data)

    def flush(self) -> list[Sample]:
        """End of input: a header whose message cannot complete any more is skipped and the scan goes on, so
        messages held behind a false header are not lost."""
        samples = SampleParts(self._scan(self._last_rx, final=True)).samples()
        self.stats.bytes_skipped += len(self._buffer)
        self._buffer.clear()
        return samples

    def _scan(self, rx_time_s: float | None, final: bool, buf: bytes | None = None, start: int = 0,
              parts: list | None = None) -> list:
        """The samples of the complete messages in the buffer (or in ``buf``, a read scanned without copying it
        into the empty buffer: its incomplete tail is kept there), in order: :class:`Sample` values, and a
        :class:`SampleBlock` for each run of :data:`RUN_MIN` or more messages of one layout (:meth:`_run`).
        ``start``, ``parts``: where in ``buf`` to go on, after the samples ``parts`` read before it."""
        held = buf is None
        if held:
            buf = self._buffer
        samples: list = [] if parts is None else parts
        matrices: list[tuple[int, tuple[float, ...]]] = []    # (row in samples, RotationMatrix): one call per read
        pos = start
        n = len(buf)
        while True:
            start = buf.find(PREAMBLE, pos)
            if start < 0:
                self.stats.bytes_skipped += n - pos
                pos = n
                break
            self.stats.bytes_skipped += start - pos
            pos = start
            if n - pos < 4:
                if final:
                    self.stats.bytes_skipped += 1
                    pos += 1
                    continue
                break
            length = buf[pos + 3]
            header = 4
            if self.runs and buf[pos + 2] == MID_MTDATA2 and length != 0xFF and n - pos >= RUN_MIN * (length + 5):
                run = self._run(buf, pos, length + 5)
                if run is not None:
                    samples.append(run)
                    pos += len(run) * (length + 5)
                    continue
            if length == 0xFF:
                if n - pos < 6:
                    if final:
                        self.stats.bytes_skipped += 1
                        pos += 1
                        continue
                    break
                length = (buf[pos + 4] << 8) | buf[pos + 5]
                header = 6
                if length > MAX_PAYLOAD_BYTES:
                    self.stats.bytes_skipped += 1
                    pos += 1
                    continue
            total = header + length + 1
            if n - pos < total:
                if final:
                    self.stats.bytes_skipped += 1
                    pos += 1
                    continue
                break
            if sum(buf[pos + 1:pos + total]) & 0xFF:
                self.stats.checksum_errors += 1
                self.stats.bytes_skipped += 1
                pos += 1
                continue
            mid = buf[pos + 2]
            payload = bytes(buf[pos + header:pos + header + length])
            pos += total
            self.stats.frames += 1
            if mid == MID_MTDATA2:
                msg = parse_mtdata2(payload)
                sample = self._sample_from(msg, rx_time_s)
                if sample is not None:
                    m9 = msg.items.get(XDI_ROTATION_MATRIX)
                    if msg.items.get(XDI_QUATERNION) is None and m9 is not None and len(m9) == 9:
                        matrices.append((len(samples), m9))
                    samples.append(sample)
            elif len(self.messages) < self.MAX_KEPT_MESSAGES:
                self.messages.append((mid, payload))
        if held:
            del buf[:pos]
        elif pos < n:
            self._buffer += buf[pos:]
        _matrices_to_quats(samples, matrices)
        self.stats.samples += len(samples[0]) if len(samples) == 1 and isinstance(samples[0], SampleBlock) else \
            sum(len(p) if isinstance(p, SampleBlock) else 1 for p in samples)
        return samples

    def _run(self, buf: bytes | bytearray, pos: int, size: int) -> SampleBlock | None:
        """The samples of the run of complete MTData2 messages of one layout starting at ``pos`` of ``buf``
        (``size`` bytes each), as one block, read at once (numpy over the bytes: checksums summed, headers and item
        headers compared, fields gathered, counters and clock unwrapped); None when fewer than :data:`RUN_MIN`
        messages make a run or the layout is not one :func:`_run_layout` reads (then the message-by-message path
        takes them). The same samples, flags and counts as that path. A read of whole messages as a device sends
        them costs a fixed ~20 numpy calls, however many messages it holds, and no Python object per message."""
        layout = self._last_run_layout         # a device sends one layout: the last one, checked below
        if layout is None or layout.size != size:
            layout = _cached_run_layout(bytes(buf[pos:pos + 4]), bytes(buf[pos + 4:pos + size - 1]))
            if layout is None or layout.size != size:
                return None
        count = (len(buf) - pos) // size
        end = pos + count * size
        # a copy of a buffer (it is resized after the scan); a whole read of bytes is used as it is
        data = buf if pos == 0 and end == len(buf) and type(buf) is bytes else bytes(buf[pos:end])
        flat = np.frombuffer(data, dtype=np.uint8)
        starts, fixed, expected = layout.at(count)
        # every message's byte sum (preamble included: the checksum makes it the preamble's, mod 256 in uint8) and
        # every header and item header as the layout's, compared as bytes (where numpy's == and all() are four calls)
        sums = np.add.reduceat(flat, starts, dtype=np.uint8)
        heads = flat.take(fixed)
        if heads.tobytes() == expected and sums.tobytes() == expected[:count]:
            k = count
        else:
            good = (sums == PREAMBLE) & (heads[:count] == PREAMBLE) & \
                (heads[count:].reshape(count, -1) == layout.template[1:]).all(axis=1)
            k = count if good.all() else int(np.argmin(good))
        if k < RUN_MIN:
            if k == 0 and layout is self._last_run_layout:       # another layout now: look it up
                self._last_run_layout = None
                return self._run(buf, pos, size)
            return None
        self._last_run_layout = layout
        msgs = np.frombuffer(data, dtype=layout.dtype, count=k)
        fields = layout.fields
        gap = None
        counter = None
        if XDI_PACKET_COUNTER in fields:
            counter, steps = unwrap_run(self._counter, msgs[fields[XDI_PACKET_COUNTER]])
            if steps is not None:              # not every step 1: samples lost, or the counter stood or went back
                gap = steps != 1
                if not self._have_counter:
                    gap[0] = False
            self._have_counter = True
        ticks, steps = unwrap_run(self._time_fine, msgs[fields[XDI_SAMPLE_TIME_FINE]], forward=True,
                                  dtype=np.float64)          # (float ticks / Hz: the same times, a cheaper call)
        if steps is not None:                  # a step not forward: the clock stood still or went back
            gap_t = steps == 0
            if not self._have_time:
                gap_t[0] = False
            gap = gap_t if gap is None else gap | gap_t
        self._have_time = True
        if gap is None:
            flags = np.zeros(k, dtype=np.int64)
        else:
            flags = gap.astype(np.int64)       # FLAG_GAP_BEFORE is bit 0
            self.stats.gaps += int(np.count_nonzero(gap))
        if XDI_STATUS_WORD in fields:
            status = msgs[fields[XDI_STATUS_WORD]].astype(np.int64)
            flags |= np.where(status & STATUS_CLIPPING_MASK, FLAG_SATURATED, 0)
        self.stats.frames += k
        columns = {"t_s": ticks / SAMPLE_TIME_FINE_HZ, "flags": flags, "sensor_id": self.sensor_id,
                   "counter": counter, "mag_unit": layout.mag_unit}
        for name, column in layout.columns:
            columns[name] = msgs[column].astype(np.float64)
        return trusted_block(**columns)

    def _sample_from(self, msg: MTData2, rx_time_s: float | None) -> Sample | None:
        items = msg.items
        flags = 0
        counter = None
        if XDI_PACKET_COUNTER in items:
            counter, step = self._counter.update(items[XDI_PACKET_COUNTER])
            if self._have_counter and step != 1:
                flags |= FLAG_GAP_BEFORE   # samples lost, or the counter stood still or went back
            self._have_counter = True
        if XDI_SAMPLE_TIME_FINE in items:
            ticks, step = self._time_fine.update(items[XDI_SAMPLE_TIME_FINE])
            t_s = ticks / SAMPLE_TIME_FINE_HZ
            if step is None and self._have_time:
                flags |= FLAG_GAP_BEFORE   # the clock stood still or went back
            self._have_time = True
        else:
            t_s = float("nan") if rx_time_s is None else rx_time_s
            flags |= FLAG_HOST_TIME
        status = items.get(XDI_STATUS_WORD)
        if isinstance(status, int) and status & STATUS_CLIPPING_MASK:
            flags |= FLAG_SATURATED
        if flags & FLAG_GAP_BEFORE:
            self.stats.gaps += 1
        q_wxyz = items.get(XDI_QUATERNION)    # (a RotationMatrix instead is converted with the read's others)
        mag = items.get(XDI_MAGNETIC_FIELD)
        return Sample(
            sensor_id=self.sensor_id,
            t_s=t_s,
            gyro_rad_s=_vec(items.get(XDI_RATE_OF_TURN), 3),
            accel_m_s2=_vec(items.get(XDI_ACCELERATION), 3),
            mag=_vec(mag, 3),
            mag_unit="au" if mag is not None else "",
            quat_wxyz=_vec(q_wxyz, 4),
            delta_q_wxyz=_vec(items.get(XDI_DELTA_Q), 4),
            counter=counter,
            flags=flags,
        )


def _vec(values, width: int):
    """A ``width``-tuple of floats (struct gives floats already), or None."""
    if values is None or len(values) != width:
        return None
    return values if type(values) is tuple else tuple(float(v) for v in values)


def encode_mtdata2(items: list[tuple[int, bytes]]) -> bytes:
    """Build an MTData2 message from ``(xdi, data)`` pairs (data already big-endian encoded)."""
    payload = b"".join(struct.pack(">HB", xdi, len(data)) + data for xdi, data in items)
    return build_message(MID_MTDATA2, payload)
