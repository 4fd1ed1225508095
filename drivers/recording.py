"""MCAP recordings: the exact bytes of every ``read()``, with receive times, events and metadata.

One file per session (see ``docs/recording.md``): raw bytes on ``/raw/<port>`` (one message per read, never
coalesced), events on ``/events`` (JSON), decoded samples on ``/samples/<sensor>`` (JSON with a JSON Schema, a
convenience copy that Foxglove and PlotJuggler can plot) and one ``imurig`` metadata record.

Written as compressed chunks (zstd by default), a chunk closed and written at least every ``flush_interval_s`` (a
timer thread at the edge does it even when no message arrives), so a killed process loses at most the last fraction
of a second. The reader (``drivers/recording_reader.py``) never trusts a length field: every record must fit in
what is left of the file (which is memory-mapped, so nothing is allocated for a length that is not there), a file
cut short reads back to its last whole record (its last whole chunk, in a file imurig wrote; its last whole
message, in an unchunked one), a damaged record (a chunk failing its checksum, a malformed metadata record) is
skipped as a :class:`Hole` and the reading goes on at the next sound record, chunks are bounded in what they may
decompress to, and duplicated or swapped chunks are read once, in log-time order. All of it is reported
(:attr:`Recording.truncated`, :attr:`Recording.holes`, :meth:`Recording.report_lines`). Nothing in a file is ever
executed or unpickled.
"""
from __future__ import annotations

import errno
import json
import math
import mmap
import os
import shlex
import socket
import struct
import sys
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from imurig.errors import InputError

if TYPE_CHECKING:   # numpy comes with drivers.sample: keep the recorder's import light for the serial edge
    from imurig.drivers.sample import Sample

RAW_TOPIC_PREFIX = "/raw/"
SAMPLES_TOPIC_PREFIX = "/samples/"
EVENTS_TOPIC = "/events"
METADATA_NAME = "imurig"
MCAP_MAGIC = b"\x89MCAP0\r\n"

# the opcodes the writer uses (the reader, drivers/recording_reader.py, has the rest)
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
_U64 = struct.Struct("<Q")

#: No record of an imurig recording comes near this; a longer one is treated as damage, never allocated.
RECORD_SIZE_LIMIT = 1 << 28   # 256 MiB

#: JSON Schema of a decoded sample (``/samples/<sensor>``). Fields that a sample does not have are left out.
SAMPLE_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "imurig.Sample",
    "description": "One decoded IMU sample, SI units, sensor frame (imurig drivers.sample.Sample).",
    "type": "object",
    "properties": {
        "t_s": {"type": "number", "description": "device time in s (host receive time when flags has bit 2)"},
        "gyro_rad_s": {"type": "array", "items": {"type": ["number", "null"]}, "minItems": 3, "maxItems": 3,
                       "description": "angular rate, sensor frame, rad/s"},
        "accel_m_s2": {"type": "array", "items": {"type": ["number", "null"]}, "minItems": 3, "maxItems": 3,
                       "description": "specific force, sensor frame, m/s²"},
        "mag": {"type": "array", "items": {"type": ["number", "null"]}, "minItems": 3, "maxItems": 3,
                "description": "magnetic field, sensor frame, in mag_unit"},
        "mag_unit": {"type": "string", "description": "uT, gauss or au"},
        "quat_wxyz": {"type": "array", "items": {"type": ["number", "null"]}, "minItems": 4, "maxItems": 4,
                      "description": "device orientation q_ref_sensor, scalar first"},
        "delta_q_wxyz": {"type": "array", "items": {"type": ["number", "null"]}, "minItems": 4, "maxItems": 4,
                         "description": "device rotation increment over the sample interval, scalar first"},
        "delta_theta_rad": {"type": "array", "items": {"type": ["number", "null"]}, "minItems": 3, "maxItems": 3,
                            "description": "device angle increment, rad, over delta_t_s"},
        "delta_t_s": {"type": "number", "description": "integration interval of delta_theta_rad, s"},
        "counter": {"type": "integer", "description": "device packet/sample counter, unwrapped"},
        "flags": {"type": "integer", "description": "bit 0 gap before, bit 1 saturated, bit 2 host time"},
    },
    "required": ["t_s", "flags"],
}

#: JSON Schema of an event (``/events``): ``event`` names the kind, the other fields depend on it.
EVENT_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "imurig.Event",
    "description": "open, close, error, reconnect, baud, mark (imurig recording event)",
    "type": "object",
    "properties": {
        "event": {"type": "string"},
        "port": {"type": "string"},
        "baud": {"type": "integer"},
        "protocol": {"type": "string"},
        "device": {"type": "string"},
        "message": {"type": "string"},
    },
    "required": ["event"],
}

@dataclass(frozen=True)
class ChannelSchema:
    """The schema of a channel: ``name`` (``sensor_msgs/msg/Imu``), ``encoding`` (``ros2msg``, ``jsonschema``)
    and its text as ``data``, as MCAP and the Foxglove WebSocket protocol carry it."""

    name: str
    encoding: str
    data: bytes


_VECTOR_FIELDS = ("gyro_rad_s", "accel_m_s2", "mag", "quat_wxyz", "delta_q_wxyz", "delta_theta_rad")


def sample_to_json(sample: Sample) -> dict:
    """The JSON object of a sample as written on ``/samples/<sensor>`` (fields that are None are left out)."""
    out: dict = {"t_s": sample.t_s}
    for name in _VECTOR_FIELDS:
        value = getattr(sample, name)
        if value is not None:
            out[name] = list(value)
    if sample.mag is not None and sample.mag_unit:
        out["mag_unit"] = sample.mag_unit
    if sample.delta_t_s is not None:
        out["delta_t_s"] = sample.delta_t_s
    if sample.counter is not None:
        out["counter"] = sample.counter
    out["flags"] = sample.flags
    return out


_float_text = float.__repr__          # what json writes for a float (shortest text that reads back the same)
_int_text = int.__repr__
_VECTOR_OPEN = {name: f', "{name}": [' for name in _VECTOR_FIELDS}


def sample_json_bytes(sample: Sample) -> bytes:
    """The ``/samples/<sensor>`` message of ``sample``: exactly the bytes of ``json.dumps(sample_to_json(sample))``
    (NaN and infinities as null), built without the dict and the encoder object: ~5 µs for a sample of nine floats,
    against ~10. Every sample a live reader decodes is recorded on the reader's thread, which holds the GIL the GUI
    thread waits for."""
    try:
        parts = ['{"t_s": ', _float_text(sample.t_s)]
        for name in _VECTOR_FIELDS:
            value = getattr(sample, name)
            if value is not None:
                parts += (_VECTOR_OPEN[name], ", ".join(map(_float_text, value)), "]")
        if sample.mag is not None and sample.mag_unit:
            parts += (', "mag_unit": ', json.encoder.encode_basestring_ascii(sample.mag_unit))
        if sample.delta_t_s is not None:
            parts += (', "delta_t_s": ', _float_text(sample.delta_t_s))
        if sample.counter is not None:
            parts += (', "counter": ', _int_text(sample.counter))
        parts += (', "flags": ', _int_text(sample.flags), "}")
    except TypeError:                 # a value that is not a float or an int: json's own rules (and errors)
        return _sample_json_text(sample_to_json(sample)).encode()
    text = "".join(parts)
    if "nan" in text or "inf" in text:          # float text of a non-finite value (no field name has either)
        return _sample_json_text(sample_to_json(sample)).encode()
    return text.encode()


def _sample_json_text(sample_json: dict) -> str:
    try:
        return json.dumps(sample_json, allow_nan=False)
    except ValueError:
        return json.dumps(_finite_or_null(sample_json), allow_nan=False)


def sample_from_json(sensor_id: str, obj: dict) -> Sample | None:
    """The :class:`Sample` of a ``/samples/<sensor>`` message, or None when the object is not one."""
    from imurig.drivers.sample import Sample

    try:
        kwargs = {"sensor_id": sensor_id, "t_s": float(obj["t_s"]), "flags": int(obj.get("flags", 0))}
        for name in _VECTOR_FIELDS:
            if name in obj:
                kwargs[name] = tuple(math.nan if v is None else float(v) for v in obj[name])
        if "mag" in obj:
            kwargs["mag_unit"] = str(obj.get("mag_unit", ""))
        if "delta_t_s" in obj:
            kwargs["delta_t_s"] = float(obj["delta_t_s"])
        if "counter" in obj:
            kwargs["counter"] = int(obj["counter"])
        return Sample(**kwargs)
    except (KeyError, TypeError, ValueError, AttributeError):
        return None


def session_metadata(protocol: str | None = None, port: str | None = None, rig_path: str | Path | None = None,
                     argv: list[str] | None = None, *, host_info: bool = True, **extra) -> dict[str, str]:
    """The metadata record of a session: imurig version, host, command line, start time and rig file contents.

    Parameters
    ----------
    host_info : False leaves out the host name and the command line (which hold this machine's name, paths and
        port names); the writer stores whatever metadata it is given.
    protocol, port : the wire protocol and port of a one-port session (convert and replay read ``protocol``).
    rig_path : the rig file; its text is stored under ``rig`` (an unreadable file raises :class:`InputError`).
    argv : the command line (default ``sys.argv``).
    extra : more ``key=value`` pairs, stored as strings.
    """
    from imurig import __version__

    meta = {"imurig_version": __version__}
    if host_info:
        meta["host"] = socket.gethostname()
        meta["command_line"] = shlex.join(sys.argv if argv is None else argv)
    meta["started_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    meta["python"] = sys.version.split()[0]
    if protocol:
        meta["protocol"] = protocol
    if port:
        meta["port"] = port
    if rig_path is not None:
        try:
            meta["rig"] = Path(rig_path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{rig_path}: cannot read the rig file ({exc})") from None
        meta["rig_path"] = str(rig_path)
    meta.update({k: str(v) for k, v in extra.items()})
    return meta


_MESSAGE_RECORD = struct.Struct("<BQHIQQ")   # opcode, length, channel, sequence, log_time, publish_time
_CHUNK_RECORD_HEAD = struct.Struct("<BQQQQII")  # opcode, length, start, end, uncompressed size, crc, name length
_OP_MESSAGE_INDEX = 0x07
#: chunk compression of a recording: zstd (level 1: about 1.8× on raw IMU bytes at ~150 MB/s, see recording.md)
DEFAULT_COMPRESSION = "zstd"
ZSTD_LEVEL = 1
#: a chunk is closed at every flush (≤ flush_interval_s) or when its messages reach this many bytes
CHUNK_BYTES = 1 << 20
#: What a failing file raises: OSError (disk full, I/O error, removed), ValueError (file object closed underneath).
_FILE_ERRORS = (OSError, ValueError)


class _McapStream:
    """An MCAP file written as compressed chunks, each followed by its message indexes, with the summary (schemas,
    channels, statistics, metadata index, chunk indexes) and the footer that indexed readers use.

    Messages are appended to the open chunk in memory (one ``struct`` call each: the hot path, one per ``read()``
    of every port); :meth:`take_chunk` hands it over and :meth:`write_chunk` compresses and writes it with one
    MessageIndex record per channel, so that what is on disk is always whole chunks. Schema, Channel and Metadata records go to the file at once, at
    the top level, before any chunk that holds messages of theirs. ``mcap``'s own record classes serialise the
    rare records.
    """

    def __init__(self, file: BinaryIO, library: str, compression: str = DEFAULT_COMPRESSION,
                 chunk_bytes: int = CHUNK_BYTES) -> None:
        from mcap.records import Header

        self._file = file
        self._pos = 0
        self._schemas: list = []
        self._channels: list = []
        self._metadata_index: list = []
        self._chunk_indexes: list = []
        self.compression, self._compress = _compressor(compression)
        self.chunk_bytes = chunk_bytes
        self.channel_counts: dict[int, int] = {}
        self.message_count = 0
        self.start_time = self.end_time = None
        self._chunk = bytearray()
        self._index: dict[int, list[int]] = {}      # channel -> [log_time, offset, log_time, offset, ...]
        self._chunk_start = self._chunk_end = 0
        self._raw(MCAP_MAGIC)
        self._put(Header(profile="", library=library))

    def _raw(self, data: bytes) -> None:
        self._file.write(data)
        self._pos += len(data)

    def _put(self, record) -> tuple[int, int]:
        from mcap.data_stream import RecordBuilder

        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        offset = self._pos
        self._raw(data)
        return offset, len(data)

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        from mcap.records import Schema

        record = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(record)
        self._put(record)
        return record.id

    def channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        from mcap.records import Channel

        record = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                         schema_id=schema_id, metadata={})
        self._channels.append(record)
        self._put(record)
        self.channel_counts[record.id] = 0
        return record.id

    def metadata(self, name: str, values: dict[str, str]) -> None:
        from mcap.records import Metadata, MetadataIndex

        offset, length = self._put(Metadata(name=name, metadata=values))
        self._metadata_index.append(MetadataIndex(offset=offset, length=length, name=name))

    def message(self, channel: int, sequence: int, log_time_ns: int, data: bytes) -> int:
        """Append one message to the open chunk (it reaches the file with :meth:`write_chunk`); returns the bytes
        now pending in the chunk."""
        chunk = self._chunk
        at = len(chunk)
        index = self._index.get(channel)
        if index is None:
            index = self._index[channel] = []
        if not at:
            self._chunk_start = self._chunk_end = log_time_ns
        elif log_time_ns < self._chunk_start:
            self._chunk_start = log_time_ns
        elif log_time_ns > self._chunk_end:
            self._chunk_end = log_time_ns
        index += (log_time_ns, at)
        chunk += _MESSAGE_RECORD.pack(_OP_MESSAGE, 22 + len(data), channel, sequence & 0xFFFFFFFF, log_time_ns,
                                      log_time_ns)
        chunk += data
        self.channel_counts[channel] += 1
        self.message_count += 1
        return at + 31 + len(data)

    @property
    def chunk_pending(self) -> int:
        """Bytes of messages not yet written (the open chunk, uncompressed)."""
        return len(self._chunk)

    def take_chunk(self) -> "_OpenChunk | None":
        """The open chunk, handed over for :meth:`write_chunk` (None when empty); a new one is opened."""
        if not self._chunk:
            return None
        chunk = _OpenChunk(self._chunk, self._index, self._chunk_start, self._chunk_end)
        self._chunk = bytearray()
        self._index = {}
        return chunk

    def write_chunk(self, chunk: "_OpenChunk | None") -> None:
        """Compress a chunk from :meth:`take_chunk` and write it, then its message indexes. Chunks must be written
        in the order they were taken (the caller's lock sees to it)."""
        from mcap.records import ChunkIndex

        if chunk is None:
            return
        records = chunk.records
        compression = self.compression
        compressed = self._compress(records) if compression else records
        if len(compressed) >= len(records):        # incompressible: store it (readers need no codec then)
            compressed, compression = records, ""
        name = compression.encode()
        head = _CHUNK_RECORD_HEAD.pack(_OP_CHUNK, 8 + 8 + 8 + 4 + 4 + len(name) + 8 + len(compressed),
                                       chunk.start, chunk.end, len(records),
                                       0 if compression else zlib.crc32(records), len(name))
        start = self._pos
        chunk_length = len(head) + len(name) + 8 + len(compressed)
        indexes, offsets, at = [], {}, start + chunk_length
        for channel, flat in chunk.index.items():
            n = len(flat) // 2
            record = struct.pack(f"<BQHI{len(flat)}Q", _OP_MESSAGE_INDEX, 2 + 4 + 16 * n, channel, 16 * n, *flat)
            offsets[channel] = at
            at += len(record)
            indexes.append(record)
        for part in (head, name, _U64.pack(len(compressed)), compressed, *indexes):   # no copy of the chunk
            self._file.write(part)
        self._pos = at
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=chunk.start, message_end_time=chunk.end, chunk_start_offset=start,
            chunk_length=chunk_length, message_index_offsets=offsets, message_index_length=at - start - chunk_length,
            compression=compression, compressed_size=len(compressed), uncompressed_size=len(records)))
        if self.start_time is None or chunk.start < self.start_time:
            self.start_time = chunk.start
        if self.end_time is None or chunk.end > self.end_time:
            self.end_time = chunk.end

    def finish(self) -> None:
        from mcap.data_stream import RecordBuilder
        from mcap.records import DataEnd, Footer, Statistics, SummaryOffset

        self.write_chunk(self.take_chunk())
        self._put(DataEnd(data_section_crc=0))
        summary_start = self._pos
        builder = RecordBuilder()
        offsets = []
        stats = Statistics(attachment_count=0, channel_count=len(self._channels),
                           channel_message_counts=dict(self.channel_counts), chunk_count=len(self._chunk_indexes),
                           message_count=self.message_count, message_end_time=self.end_time or 0,
                           message_start_time=self.start_time or 0, metadata_count=len(self._metadata_index),
                           schema_count=len(self._schemas))
        for opcode, group in ((_OP_SCHEMA, self._schemas), (_OP_CHANNEL, self._channels), (0x0B, [stats]),
                              (0x0D, self._metadata_index), (0x08, self._chunk_indexes)):
            if group:
                start = builder.count
                for record in group:
                    record.write(builder)
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                             group_length=builder.count - start))
        summary_offset_start = summary_start + builder.count
        for record in offsets:
            record.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", _OP_FOOTER, 20, summary_start, summary_offset_start), crc)
        self._raw(summary)
        self._put(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc))
        self._raw(MCAP_MAGIC)


@dataclass
class _OpenChunk:
    """Message records of a chunk not yet written, with their index (channel -> [log_time, offset, ...]) and the
    time range they span (ns)."""

    records: bytearray
    index: dict[int, list[int]]
    start: int
    end: int


def _compressor(name: str):
    """``(compression name, function bytes -> bytes)`` for a chunk compression: ``zstd``, ``lz4`` or ``""``."""
    if name == "zstd":
        import zstandard

        # the frame's own checksum (xxhash) finds a damaged chunk: the chunk's CRC field is left 0 (MCAP: "none")
        return name, zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_checksum=True).compress
    if name == "lz4":
        import lz4.frame

        return name, lambda data: lz4.frame.compress(data, content_checksum=True)
    if name == "":
        return name, bytes
    raise ValueError(f"chunk compression {name!r}: expected zstd, lz4 or '' (none)")


class RecordingWriter:
    """Write a session to MCAP. Times passed in are host monotonic seconds (``time.monotonic()``).

    The monotonic clock is mapped to wall time once, at start, so ``log_time`` is comparable across files yet never
    jumps with NTP adjustments. Thread-safe: a reader thread may call :meth:`write_raw` while another thread writes
    events. A timer thread flushes the file every ``flush_interval_s`` (0.1 s) when something is pending, so a
    killed process loses at most that much; ``fsync=True`` also pushes each flush to the disk (power loss).
    Writes after :meth:`close` are counted in ``dropped_after_close``, never raised.

    A file that fails while recording (disk full, the file removed or closed underneath, any ``OSError``, in a
    write or in the flush thread) is never raised to the writer's callers either: the first failure is kept in
    :attr:`error` (:attr:`error_text` says it in one line, ``"<file>: <reason>"``), nothing more is written, and
    later writes are counted in ``dropped_after_error``. The sources sharing the writer look at :attr:`error` and
    report it; the data they read goes on. Such a file gets no footer: it reads back, cut short, to its last
    whole chunk (what was flushed before the failure).
    """

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None, flush_interval_s: float = 0.1,
                 *, fsync: bool = False, flush_thread: bool = True, compression: str = DEFAULT_COMPRESSION,
                 chunk_bytes: int = CHUNK_BYTES):
        from imurig import __version__

        self.path = Path(path)
        _compressor(compression)                        # a bad name is the caller's mistake: before the file exists
        try:
            self._file: BinaryIO = open(self.path, "wb")
        except OSError as exc:
            raise InputError(f"{self.path}: cannot create the recording ({exc.strerror})") from None
        self._lock = threading.Lock()            # the open chunk, the counters, the state
        self._file_lock = threading.Lock()       # the file, taken after _lock: chunks compress outside _lock
        self._writer = _McapStream(self._file, library=f"imurig {__version__}", compression=compression,
                                   chunk_bytes=chunk_bytes)
        self._chunk_bytes = chunk_bytes
        self._schema_ids: dict[ChannelSchema, int] = {}
        self._wall_minus_mono_ns = time.time_ns() - time.monotonic_ns()
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._flush_interval_s = flush_interval_s
        self._fsync = fsync
        self._last_flush = time.monotonic()
        self._dirty = False
        self._raw_schema = 0  # schemaless: octet stream
        self._json_schema = self._writer.schema("imurig.Event", "jsonschema", json.dumps(EVENT_SCHEMA).encode())
        self._sample_schema = self._writer.schema("imurig.Sample", "jsonschema", json.dumps(SAMPLE_SCHEMA).encode())
        if metadata:
            self._writer.metadata(METADATA_NAME, {k: str(v) for k, v in metadata.items()})
        self._file.flush()
        self._closed = False
        self.messages = 0
        self.dropped_after_close = 0
        self.error: Exception | None = None     # the first failure of the file; see the class docstring
        self.error_text = ""
        self.dropped_after_error = 0
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._flusher: threading.Thread | None = None
        self._inline_flush_s = flush_interval_s
        if flush_thread and flush_interval_s > 0:
            self._inline_flush_s = 2 * flush_interval_s
            self._flusher = threading.Thread(target=self._flush_loop, name=f"flush {self.path.name}", daemon=True)
            self._flusher.start()

    def _flush_loop(self) -> None:
        """Every ``flush_interval_s``: take the open chunk and write it. The chunk is compressed and written
        holding only the file lock, so the threads that write messages go on meanwhile (the codecs release the
        GIL: the compression runs on another core)."""
        while True:
            self._wake.wait(self._flush_interval_s)   # an interval, or sooner when a chunk is full
            self._wake.clear()
            if self._stop.is_set():
                return
            with self._lock:
                if self._closed or self.error is not None:
                    return
                if not self._dirty:
                    continue
                chunk = self._writer.take_chunk()
                self._dirty = False
                self._last_flush = time.monotonic()
                self._file_lock.acquire()        # before _lock is let go: chunks reach the file in their order
            failure = None
            try:
                self._write_out(chunk)
            except _FILE_ERRORS as exc:
                failure = exc
            finally:
                self._file_lock.release()
            if failure is not None:
                with self._lock:
                    self._latch(failure)
                return

    def _flush_locked(self, now: float) -> None:
        """Write the open chunk and flush, in the calling thread (``_lock`` held)."""
        chunk = self._writer.take_chunk()        # what is on disk is whole chunks: close the open one first
        self._dirty = False
        self._last_flush = now
        with self._file_lock:
            self._write_out(chunk)

    def _write_out(self, chunk: _OpenChunk | None) -> None:
        """Write a taken chunk and push the file to the OS (``_file_lock`` held)."""
        self._writer.write_chunk(chunk)
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        # Writes to a removed file succeed and go nowhere: say so instead of recording into the void.
        if os.fstat(self._file.fileno()).st_nlink == 0:
            raise FileNotFoundError(errno.ENOENT, "the file was removed while recording")

    def _latch(self, exc: Exception) -> None:
        """Keep the first failure of the file (lock held); a ValueError that is not a closed file is a bug."""
        if isinstance(exc, ValueError) and not self._file.closed:
            raise exc
        if self.error is None:
            reason = "the file was closed while recording" if isinstance(exc, ValueError) else \
                (exc.strerror or str(exc) or type(exc).__name__)
            self.error = exc
            self.error_text = f"{self.path}: {reason}"

    def _channel(self, topic: str, encoding: str, schema_id: int) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            with self._file_lock:
                channel = self._channels[topic] = self._writer.channel(topic, encoding, schema_id)
        return channel

    @property
    def clock_offset_ns(self) -> int:
        """``log_time`` minus host monotonic time, ns: the wall clock at start minus the monotonic clock."""
        return self._wall_minus_mono_ns

    def log_time_ns(self, rx_time_s: float) -> int:
        """Map a host monotonic time (s) to the file's ``log_time`` (ns since the Unix epoch)."""
        return int(round(rx_time_s * 1e9)) + self._wall_minus_mono_ns

    def write_raw(self, port: str, data: bytes, rx_time_s: float) -> None:
        """Record the bytes of one ``read()`` from ``port``, received at host monotonic time ``rx_time_s`` (s)."""
        self._add(RAW_TOPIC_PREFIX + port.strip("/"), "application/octet-stream", self._raw_schema,
                  self.log_time_ns(rx_time_s), bytes(data))

    def write_raw_log_time(self, port: str, data: bytes, log_time_ns: int) -> None:
        """Record raw bytes with an explicit ``log_time`` (ns), e.g. when converting an existing capture."""
        self._add(RAW_TOPIC_PREFIX + port.strip("/"), "application/octet-stream", self._raw_schema,
                  int(log_time_ns), bytes(data))

    def write_event(self, kind: str, rx_time_s: float | None = None, **fields) -> None:
        """Record an event (open, close, error, reconnect, baud, mark) as JSON (flushed at once in a live file:
        :meth:`write_event_object`); ``rx_time_s`` defaults to now."""
        t = time.monotonic() if rx_time_s is None else rx_time_s
        self.write_event_log_time(kind, self.log_time_ns(t), **fields)

    def write_event_log_time(self, kind: str, log_time_ns: int, **fields) -> None:
        """:meth:`write_event` with an explicit ``log_time`` (ns), e.g. when converting a file."""
        self.write_event_object({"event": kind, **fields}, log_time_ns)

    def write_event_object(self, event: dict, log_time_ns: int) -> None:
        """Record an event given as its JSON object (``{"event": kind, ...}``) at ``log_time`` (ns). A live file
        (one with the flush thread) is flushed at once, so a process killed right after still has the event; a
        batch conversion (``flush_thread=False``) lets it ride with its chunk instead of closing one per event."""
        self._add(EVENTS_TOPIC, "json", self._json_schema, int(log_time_ns),
                  json.dumps(event, default=str).encode())
        if self._flusher is not None:
            self.flush()

    def write_sample(self, sensor_id: str, sample_json: dict, rx_time_s: float) -> None:
        """Record a decoded sample given as its JSON object (see :func:`sample_to_json`)."""
        self.write_sample_log_time(sensor_id, sample_json, self.log_time_ns(rx_time_s))

    def write_sample_log_time(self, sensor_id: str, sample_json: dict, log_time_ns: int) -> None:
        """:meth:`write_sample` with an explicit ``log_time`` (ns). A NaN or infinite value is written as null
        (JSON has no NaN)."""
        self._add(SAMPLES_TOPIC_PREFIX + sensor_id.strip("/"), "json", self._sample_schema, int(log_time_ns),
                  _sample_json_text(sample_json).encode())

    def write_decoded_samples(self, sensor_id: str, samples, rx_time_s: float) -> None:
        """Record the decoded samples of one read on ``/samples/<sensor_id>``, all at the read's host receive time
        ``rx_time_s`` (s): what :meth:`write_sample` of each writes, under one take of the lock."""
        log_time_ns = self.log_time_ns(rx_time_s)
        self._add_many(SAMPLES_TOPIC_PREFIX + sensor_id.strip("/"), "json", self._sample_schema,
                       [log_time_ns] * len(samples), [sample_json_bytes(s) for s in samples])

    def write_message(self, topic: str, data: bytes, log_time_ns: int, message_encoding: str,
                      schema: ChannelSchema | None = None) -> None:
        """Record one message of any channel: ``topic`` with its ``message_encoding`` (``cdr``, ``json``, ...) and
        ``schema`` (None: schemaless), at ``log_time`` (ns). A channel is defined by its first message; the same
        topic with another encoding or schema later keeps the first. How the standard channels (ROS 2 messages of
        ``imurig.rig.channels.messages``) and the channels of other tools reach a recording."""
        self.write_messages(topic, (bytes(data),), (int(log_time_ns),), message_encoding, schema)

    def write_messages(self, topic: str, datas, log_times_ns, message_encoding: str,
                       schema: ChannelSchema | None = None) -> None:
        """:meth:`write_message` of each of ``datas`` (bytes) at its ``log_times_ns`` (ints), in order, under one
        take of the lock (the standard channels write a message per sample, on the GUI thread)."""
        with self._lock:
            schema_id = 0
            if schema is not None and topic not in self._channels:
                schema_id = self._schema_ids.get(schema, 0)
                if not schema_id and self.error is None and not self._closed:
                    try:
                        with self._file_lock:
                            schema_id = self._schema_ids[schema] = self._writer.schema(schema.name, schema.encoding,
                                                                                       schema.data)
                    except _FILE_ERRORS as exc:
                        self._latch(exc)
        self._add_many(topic, message_encoding, schema_id, log_times_ns, datas)

    def write_decoded(self, sample: Sample, rx_time_s: float) -> None:
        """Record a decoded :class:`Sample` on ``/samples/<sample.sensor_id>`` (a convenience copy)."""
        self.write_decoded_samples(sample.sensor_id, [sample], rx_time_s)

    def _add(self, topic: str, encoding: str, schema_id: int, log_time_ns: int, data: bytes) -> None:
        self._add_many(topic, encoding, schema_id, (log_time_ns,), (data,))

    def _add_many(self, topic: str, encoding: str, schema_id: int, log_times_ns, datas) -> None:
        """Messages of one channel (bytes, each at its ``log_time``, ns), in order, under one take of the lock."""
        if not datas:
            return
        with self._lock:
            if self._closed:
                self.dropped_after_close += len(datas)
                return
            if self.error is not None:
                self.dropped_after_error += len(datas)
                return
            done = 0
            try:
                channel = self._channels.get(topic) or self._channel(topic, encoding, schema_id)
                message = self._writer.message
                pending = 0
                for log_time_ns, data in zip(log_times_ns, datas):
                    pending = message(channel, self._sequence, log_time_ns, data)
                    self._sequence += 1
                    done += 1
                self.messages += done
                self._dirty = True
                now = time.monotonic()
                # the flush thread writes every interval; here only if it is late (or there is none)
                if now - self._last_flush >= self._inline_flush_s:
                    self._flush_locked(now)
                elif pending >= self._chunk_bytes:
                    if self._flusher is not None and pending < 4 * self._chunk_bytes:
                        self._wake.set()              # the flush thread compresses it, on the other core
                    else:                             # no flush thread, or it cannot keep up: write it here
                        chunk = self._writer.take_chunk()
                        with self._file_lock:
                            self._writer.write_chunk(chunk)
            except _FILE_ERRORS as exc:
                self._latch(exc)

    def flush(self) -> None:
        """Push everything written so far to the operating system (and to disk with ``fsync=True``); a failure
        is kept in :attr:`error`, not raised."""
        with self._lock:
            if not self._closed and self.error is None:
                try:
                    self._flush_locked(time.monotonic())
                except _FILE_ERRORS as exc:
                    self._latch(exc)

    def close(self) -> None:
        """Write the summary and footer and close the file (idempotent). After a failure (:attr:`error`) there
        is no footer to write: the file is only closed. A failure now is kept in :attr:`error`, not raised."""
        self._stop.set()
        self._wake.set()
        if self._flusher is not None and self._flusher is not threading.current_thread():
            self._flusher.join()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                if self.error is None:
                    with self._file_lock:
                        self._writer.finish()
                        self._file.flush()
            except _FILE_ERRORS as exc:
                self._latch(exc)
            try:
                self._file.close()
            except _FILE_ERRORS as exc:       # what was buffered cannot be written: the file ends before it
                self._latch(exc)

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class ChannelInfo:
    """One channel of a recording as read back: its message encoding, its schema (None: schemaless) and how many
    of its messages were recovered."""

    topic: str
    message_encoding: str
    schema: ChannelSchema | None
    messages: int = 0


@dataclass
class Hole:
    """A span of a recording that could not be read and was skipped: bytes ``[start_byte, end_byte)``, why
    (``reason``, naming the first damaged record and its byte) and how many damaged records it spans. ``kind`` is
    ``"data"`` (messages were lost: those logged from ``lost_first_ns`` to ``lost_last_ns`` when the summary's
    chunk index says so, else somewhere after ``before_ns``, the last message read before it) or ``"metadata"``
    (the metadata record: no message lost)."""

    start_byte: int
    end_byte: int
    reason: str
    kind: str = "data"
    records: int = 1
    before_ns: int | None = None
    after_ns: int | None = None
    lost_first_ns: int | None = None
    lost_last_ns: int | None = None

    def describe(self, origin_ns: int | None) -> str:
        """One line; times in s from ``origin_ns`` (the recording's first message)."""
        where = f"bytes {self.start_byte}-{self.end_byte}"
        if self.kind == "metadata":
            return (f"the metadata record at {where} is damaged ({self.reason}): the recording's metadata (imurig "
                    f"version, host, command line, protocol, ports, rig) is lost; no message is lost with it")

        def s(t):
            return "?" if t is None or origin_ns is None else f"{(t - origin_ns) * 1e-9:.3f} s"

        records = f"{self.records} damaged records, the first: " if self.records > 1 else ""
        if self.lost_first_ns is not None:
            when = f"the messages logged from {s(self.lost_first_ns)} to {s(self.lost_last_ns)} are lost"
        else:
            when = f"the messages logged between {s(self.before_ns)} and {s(self.after_ns)} are lost"
        return f"hole at {where} skipped ({records}{self.reason}): {when}"


@dataclass
class Recording:
    """What a recording holds, read back. Times are ``log_time`` in ns.

    ``truncated`` is True when the file did not end with its footer: cut short (a crash) or damaged from some
    byte on to its end (``truncation_reason`` says which and where). Everything before that point is in the
    lists; ``recovered_bytes`` of ``file_bytes`` were read as whole records. ``holes`` are the damaged spans
    skipped inside the file, each with what it lost (:class:`Hole`); everything around them is in the lists.
    """

    path: Path
    raw: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)    # port -> [(log_time_ns, bytes)]
    events: list[tuple[int, dict]] = field(default_factory=list)
    samples: dict[str, list[tuple[int, dict]]] = field(default_factory=dict)
    metadata: dict[str, str] = field(default_factory=dict)
    messages: int = 0
    truncated: bool = False            # the file ended mid-record, without its footer, or turned into garbage
    truncation_reason: str = ""
    file_bytes: int = 0
    recovered_bytes: int = 0           # bytes from the start up to the end of the last whole record
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    other_messages: int = 0            # messages on the other channels (ROS 2, ...): in ``other`` when kept
    other: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)   # topic -> [(log_time_ns, bytes)]
    channels: dict[str, ChannelInfo] = field(default_factory=dict)            # topic -> what it is, how many
    notes: list[str] = field(default_factory=list)
    holes: list[Hole] = field(default_factory=list)

    @property
    def damaged(self) -> bool:
        """True when anything was skipped: a hole, or a cut or damaged end."""
        return self.truncated or bool(self.holes)

    @property
    def lost_messages(self) -> bool:
        """True when messages may be missing: a hole of data, or a cut that is not only in the summary."""
        return any(h.kind == "data" for h in self.holes) or (
            self.truncated and not self.truncation_reason.startswith("summary section"))

    def damage_lines(self) -> list[str]:
        """One line per hole (``"<file>: hole at bytes A-B skipped (why): the messages logged from .. to .. are
        lost"``), for the commands to print."""
        return [f"{self.path}: {h.describe(self.first_log_time_ns)}" for h in self.holes]

    def report_lines(self) -> list[str]:
        """What a command says about a damaged or unusual file: :meth:`describe`, then a line per hole; empty for a
        sound file."""
        if not (self.damaged or self.notes):
            return []
        return [self.describe(), *self.damage_lines()]

    def damage_text(self) -> str:
        """Where the file is damaged, in one line (the cut, else the first hole), for an error that ends a read."""
        parts = []
        if self.holes:
            h = self.holes[0]
            first = f"{h.records} damaged records, the first: " if h.records > 1 else ""
            more = f" and {len(self.holes) - 1} more holes" if len(self.holes) > 1 else ""
            parts.append(f"damaged at bytes {h.start_byte}-{h.end_byte} ({first}{h.reason}){more}")
        if self.truncated:
            at = max([self.recovered_bytes] + [h.end_byte for h in self.holes])
            parts.append(f"damaged from byte {at} on: {self.truncation_reason}")
        return "; ".join(parts) or "not damaged"

    @property
    def span_s(self) -> float:
        """Log time from the first to the last recovered message, s."""
        if self.first_log_time_ns is None or self.last_log_time_ns is None:
            return 0.0
        return (self.last_log_time_ns - self.first_log_time_ns) * 1e-9

    def protocol_for(self, port: str) -> str | None:
        """The wire protocol of ``port`` (a raw channel, with or without its leading ``/``), or None when the
        recording does not say. The one place that reads it, in this order: the ``protocol`` of the port's last
        open event; the metadata's ``protocol:<port>``; its comma-separated ``protocol`` matched by position with
        ``ports`` (or ``port``); a ``protocol`` that names one protocol for every port."""
        key = port.strip("/")
        for _, event in reversed(self.events):
            if isinstance(event, dict) and event.get("event") == "open" \
                    and str(event.get("port", key)).strip("/") == key \
                    and isinstance(event.get("protocol"), str) and event["protocol"]:
                return event["protocol"]
        meta = self.metadata
        if meta.get(f"protocol:{key}"):
            return meta[f"protocol:{key}"]
        protocols = [p.strip() for p in meta.get("protocol", "").split(",")]
        ports = [p.strip().strip("/") for p in (meta.get("ports") or meta.get("port") or "").split(",")]
        if len(protocols) > 1 and len(protocols) == len(ports) and key in ports:
            return protocols[ports.index(key)] or None
        named = {p for p in protocols if p}
        return named.pop() if len(named) == 1 else None   # "xsens,xsens" is xsens; two names and no match: unknown

    def describe(self) -> str:
        """One line: messages per port and, for a damaged file, what was cut and how much was recovered."""
        ports = ", ".join(f"{p}: {len(c)} reads" for p, c in self.raw.items()) or "no raw channel"
        text = f"{self.path}: {self.messages} messages ({ports}), {self.span_s:.3f} s"
        if self.truncated:
            text += (f"; file was cut short ({self.truncation_reason}); recovered {self.messages} whole messages, "
                     f"{self.recovered_bytes} of {self.file_bytes} bytes, {self.span_s:.3f} s of data")
        if self.holes:
            lost = sum(1 for h in self.holes if h.kind == "data")
            n = len(self.holes)
            text += (f"; {n} damaged span{'s' * (n > 1)} skipped, {lost} with messages lost (one line each below), "
                     f"everything else read")
        for note in self.notes:
            text += f"; {note}"
        return text


def is_mcap(path: str | Path) -> bool:
    """True if the file starts with the MCAP magic."""
    with open(path, "rb") as f:
        return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def read_recording(path: str | Path, record_size_limit: int = RECORD_SIZE_LIMIT, *,
                   keep_decoded: bool = True) -> Recording:
    """Read every whole message of an MCAP recording, tolerating a file that was cut short or damaged.

    ``keep_decoded=False`` keeps only what replay and decoding use (the raw reads and the events): the decoded
    copies (``/samples/`` JSON and the standard channels, most of a file's messages and ~9× its raw bytes in
    memory) are counted in :attr:`Recording.other_messages` but not kept.

    Any MCAP file is read (unchunked, or chunked without compression; chunks compressed with zstd/lz4 are read
    when ``zstandard``/``lz4`` is installed, else skipped with a note). A damaged record is skipped and reported
    as a hole (:attr:`Recording.holes`, with the log times it lost); reading resumes at the next sound record.
    Damage that runs to the end of the file (a record longer than what is left, or than ``record_size_limit``
    bytes, with nothing sound after it) is reported as a cut. Chunks may decompress to at most
    ``recording_reader.CHUNK_UNCOMPRESSED_LIMIT`` bytes each and ``DECOMPRESSED_PER_FILE_BYTE`` times the file's
    size in all; the rest is refused.

    Raises :class:`InputError` if the file is missing, unreadable or is not MCAP; never for damage inside it.
    """
    from imurig.drivers.recording_reader import parse_recording

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such recording")
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size < len(MCAP_MAGIC) or f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise InputError(f"{path}: not an MCAP recording (no MCAP magic); a plain byte capture is read "
                                 f"with its protocol given", param="protocol")
            out = Recording(path=path, file_bytes=size)
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
                parse_recording(out, buf, size, record_size_limit, keep_decoded)
    except OSError as exc:
        raise InputError(f"{path}: cannot read the recording ({exc.strerror or exc})") from None
    return out


def read_recording_bytes(data: bytes | bytearray | memoryview, name: str = "<bytes>",
                         record_size_limit: int = RECORD_SIZE_LIMIT) -> Recording:
    """:func:`read_recording` of a recording held in memory (``name`` stands for its path in messages)."""
    if bytes(data[:len(MCAP_MAGIC)]) != MCAP_MAGIC:
        raise InputError(f"{name}: not an MCAP recording (no MCAP magic)")
    from imurig.drivers.recording_reader import parse_recording

    out = Recording(path=Path(name), file_bytes=len(data))
    parse_recording(out, memoryview(data), len(data), record_size_limit)
    return out


def _finite_or_null(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_null(v) for v in obj]
    return obj


def _json_or_raw(data: bytes) -> dict:
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return {"raw": data.hex()}
    return obj if isinstance(obj, dict) else {"value": obj}
