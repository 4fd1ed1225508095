"""MCAP written as compressed chunks, each followed by its message indexes, then the summary and footer: the
records of an imurig recording, in memory until a chunk is handed to the file (``writer.py`` decides when)."""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import BinaryIO

from imurig.drivers.recording.codec import MCAP_MAGIC

# the opcodes the writer uses (the parser, parse.py, has the rest)
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
_U64 = struct.Struct("<Q")
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")   # opcode, length, channel, sequence, log_time, publish_time
_CHUNK_RECORD_HEAD = struct.Struct("<BQQQQII")  # opcode, length, start, end, uncompressed size, crc, name length
_OP_MESSAGE_INDEX = 0x07
#: chunk compression of a recording: zstd (level 1: about 1.8× on raw IMU bytes at ~150 MB/s, see recording.md)
DEFAULT_COMPRESSION = "zstd"
ZSTD_LEVEL = 1
#: a chunk is closed at every flush (≤ flush_interval_s) or when its messages reach this many bytes
CHUNK_BYTES = 1 << 20


class _McapStream:
    """An MCAP file written as compressed chunks, each followed by its message indexes, with the summary (schemas,
    channels, statistics, metadata index, chunk indexes) and the footer that indexed readers use.

    Messages are appended to the open chunk in memory (one ``struct`` call each: the hot path, one per ``read()``
    of every port); :meth:`take_chunk` hands it over and :meth:`write_chunk` compresses and writes it with one
    MessageIndex record per channel, so that what is on disk is always whole chunks. Schema, Channel and Metadata
    records go to the file at once, at the top level, before any chunk that holds messages of theirs. ``mcap``'s own
    record classes serialise the rare records.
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

    def messages(self, channel: int, sequence: int, log_times_ns, datas) -> int:
        """:meth:`message` for each of ``log_times_ns`` (ints, ns) and ``datas`` (bytes) in turn, the sequence
        numbers counting up from ``sequence``: the same bytes, appended in one go (one join, no call per message);
        returns the bytes now pending in the chunk."""
        chunk = self._chunk
        at = len(chunk)
        index = self._index.get(channel)
        if index is None:
            index = self._index[channel] = []
        first, last = min(log_times_ns), max(log_times_ns)
        if not at:
            self._chunk_start, self._chunk_end = first, last
        else:
            self._chunk_start = min(self._chunk_start, first)
            self._chunk_end = max(self._chunk_end, last)
        pack, parts, pos = _MESSAGE_RECORD.pack, [], at
        for log_time_ns, data in zip(log_times_ns, datas):
            index += (log_time_ns, pos)
            parts += (pack(_OP_MESSAGE, 22 + len(data), channel, sequence & 0xFFFFFFFF, log_time_ns, log_time_ns),
                      data)
            pos += 31 + len(data)
            sequence += 1
        chunk += b"".join(parts)
        self.channel_counts[channel] += len(datas)
        self.message_count += len(datas)
        return pos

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
