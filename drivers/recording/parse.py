"""The tolerant MCAP parser behind :func:`imurig.drivers.recording.read_recording`: a file's records into a
:class:`~imurig.drivers.recording.Recording`, whatever damage it holds (see ``docs/recording.md``).

- **No length is trusted**: every record must fit in what is left of the file (memory-mapped: nothing is allocated
  for a length that is not there), every string, map and byte array in its record.
- **Damage is skipped, not the end**: a record that does not parse (a chunk failing its CRC or its zstd/lz4 frame
  checksum, a malformed metadata record, a broken length) is skipped, and reading goes on at the next sound record:
  the end of the damaged one when its framing held, else the next chunk the summary's chunk index names, else the
  next offset where a sound record starts (a vectorised scan; a chunk must have a consistent header and then pass
  its checksum, any other record must be followed by another). Each skipped span is a :class:`Hole` with its bytes
  and the log times it lost; damage that runs to the end of the file is a cut (``Recording.truncated``).
- **Bounded decompression**: a chunk may not declare more than :data:`CHUNK_UNCOMPRESSED_LIMIT` bytes (skipped as
  damage), and all chunks together not more than :data:`DECOMPRESSED_PER_FILE_BYTE` times the file's size (at least
  :data:`DECOMPRESSED_FLOOR`): past that the rest of the file is refused, before anything is decompressed.
- **Order**: a channel whose log time steps back, or a chunk that repeats an earlier one, makes a second pass that
  drops exact duplicate messages (same channel, sequence, log time and bytes) and puts every channel in log-time
  order, and says so in ``Recording.notes``.
"""
from __future__ import annotations

import bisect
import struct
import zlib
from operator import itemgetter

from imurig.drivers.recording.codec import (EVENTS_TOPIC, MCAP_MAGIC, METADATA_NAME, RAW_TOPIC_PREFIX,
                                            SAMPLES_TOPIC_PREFIX, ChannelSchema, _json_or_raw)
from imurig.drivers.recording.contents import ChannelInfo, Hole, Recording

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_CHUNK_INDEX, _OP_METADATA, _OP_DATA_END = 0x08, 0x0C, 0x0F
_OP_NAMES = {0x01: "Header", 0x02: "Footer", 0x03: "Schema", 0x04: "Channel", 0x05: "Message", 0x06: "Chunk",
             0x07: "MessageIndex", 0x08: "ChunkIndex", 0x09: "Attachment", 0x0A: "AttachmentIndex",
             0x0B: "Statistics", 0x0C: "Metadata", 0x0D: "MetadataIndex", 0x0E: "SummaryOffset", 0x0F: "DataEnd"}
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQI")
_CHUNK_INDEX_HEAD = struct.Struct("<QQQQ")     # message start, end, chunk offset, chunk length
_FOOTER_SIZE = 9 + 20
_COMPRESSIONS = (b"", b"zstd", b"lz4")

#: What one chunk may decompress to: imurig closes a chunk at 1 MiB of messages, other writers at a few MiB; a
#: chunk must hold at least one message, and no IMU message comes near this.
CHUNK_UNCOMPRESSED_LIMIT = 64 << 20
#: What all the chunks of a file may decompress to, per byte of the file: zstd takes imurig's messages to 0.22-0.55
#: of their size (2-5x); 100x leaves room for the most repetitive data and refuses a decompression bomb.
DECOMPRESSED_PER_FILE_BYTE = 100
#: ... and at least this much, whatever the file's size (a small file of a sensor sending zeros).
DECOMPRESSED_FLOOR = 64 << 20
#: The scan for the next sound record looks at this many bytes at a time.
_SCAN_WINDOW = 1 << 20


class _Damage(Exception):
    """The data stops making sense here: the record is skipped, reading resumes at the next sound one."""


class _Refused(Exception):
    """The decompression budget is spent: nothing more is read."""


def parse_recording(out: Recording, buf, size: int, record_size_limit: int, keep_decoded: bool = True) -> None:
    """Fill ``out`` with every sound record of the MCAP file in ``buf`` (``size`` bytes, magic already checked)."""
    parser = _Parser(out, record_size_limit, keep_decoded)
    parser.parse(buf, size)
    if parser.disorder:      # a channel stepped back in time or a chunk repeated: read again, dropping duplicates
        again = Recording(path=out.path, file_bytes=out.file_bytes)
        parser = _Parser(again, record_size_limit, keep_decoded, dedupe=True)
        parser.parse(buf, size)
        parser.put_in_order()
        out.__dict__.update(again.__dict__)


class _Parser:
    """Record-by-record reader over a bounded buffer: every length is checked against what is left before use."""

    def __init__(self, out: Recording, record_size_limit: int, keep_decoded: bool = True,
                 dedupe: bool = False) -> None:
        self.out = out
        self.limit = record_size_limit
        self.keep_decoded = keep_decoded
        self.dedupe = dedupe
        self.topics: dict[int, str] = {}
        self.schemas: dict[int, ChannelSchema] = {}
        self.infos: dict[int, ChannelInfo] = {}
        self.summary_schemas: dict[int, ChannelSchema] = {}
        self.summary_channels: dict[int, tuple[int, str, str]] = {}     # id -> (schema id, topic, encoding)
        self.chunk_index: list[tuple[int, int, int, int]] = []          # (offset, length, start ns, end ns)
        self.chunk_offsets: list[int] = []
        self.chunk_starts: frozenset[int] = frozenset()     # the same, to look up: a chunk must start there
        self.chunked = False
        self.disorder = False
        self.last_time: dict[int, int] = {}       # channel id -> log time of its last message (file order)
        self.chunk_hashes: set[int] = set()
        self.seen: set = set()                    # dedupe: (channel, sequence, log time, bytes)
        self.duplicates = 0
        self.orphans = 0                          # messages in sound chunks on a channel never defined
        self.decompressed = 0
        self.budget = 0
        self.chunk_verified = False               # the chunk just read passed a CRC or a frame checksum
        self.last_ns: int | None = None           # log time of the last message read (file order)
        self.messages_at_hole = -1                # out.messages when the last hole was recorded
        self.open_hole: Hole | None = None        # the last hole, until a message after it is read

    # --- the file ---------------------------------------------------------------------------------------------

    def parse(self, buf, size: int) -> None:
        out = self.out
        self.buf, self.size = buf, size
        self.budget = max(DECOMPRESSED_FLOOR, DECOMPRESSED_PER_FILE_BYTE * size)
        self._read_summary(buf, size)
        pos = len(MCAP_MAGIC)
        out.recovered_bytes = pos
        seen_header = seen_data_end = False
        weak = None              # start of the last record whose length nothing checked (all but a sound chunk)
        origin = -1              # where the last resynchronisation scanned from: each scans from further on
        try:
            while True:
                op = None
                try:
                    if pos >= size:
                        raise _Damage("no footer")
                    op, start, end = self._frame(buf, pos, size)
                    if op != _OP_CHUNK and pos in self.chunk_starts:
                        # a damaged opcode can turn a chunk into another record that frames: the index says
                        raise _Damage(f"the chunk index has a chunk at byte {pos}, the record there is "
                                      f"{_OP_NAMES.get(op, f'opcode 0x{op:02x}')}")
                    if not seen_header:
                        if op != _OP_HEADER:
                            raise _Damage(f"first record at byte {pos} is not a Header")
                        seen_header = True
                    elif op == _OP_FOOTER:
                        if buf[end:end + len(MCAP_MAGIC)] != MCAP_MAGIC:
                            raise _Damage(f"no closing magic after the Footer at byte {pos}")
                        if not seen_data_end:
                            out.notes.append("no DataEnd record before the Footer")
                        out.recovered_bytes = end + len(MCAP_MAGIC)
                        if size > out.recovered_bytes:
                            out.notes.append(f"{size - out.recovered_bytes} bytes after the closing magic ignored")
                        return
                    elif op == _OP_DATA_END:
                        seen_data_end = True
                    elif not seen_data_end:
                        self._record(buf, op, start, end)
                    if not seen_data_end or op == _OP_DATA_END:
                        out.recovered_bytes = end
                    weak = None if op == _OP_CHUNK and self.chunk_verified else pos
                    self.chunk_verified = False
                    pos = end
                except _Damage as exc:
                    if seen_data_end:   # every message is there; only the summary section is damaged
                        out.truncated = True
                        out.truncation_reason = f"summary section after the data is damaged: {exc}"
                        return
                    framed = op is not None
                    # the record before may have had a wrong length that led here: look again from its start
                    origin = weak if weak is not None and weak > origin else pos
                    nxt = self._resync(origin, end if framed else None, pos)
                    weak = None
                    if nxt is not None and nxt <= pos:
                        out.notes.append(f"damage at byte {pos} ({exc}): read on from byte {nxt}, nothing skipped")
                        pos = nxt
                        continue
                    if nxt is None and framed and end < size:
                        nxt = end          # a whole record that is damaged, and garbage after it: both said
                    if nxt is None:
                        if framed:         # a whole damaged record at the very end: a hole, then no footer
                            self._hole(pos, end, str(exc), op)
                        out.truncated = True
                        out.truncation_reason = "no footer" if framed else str(exc)
                        return
                    self._hole(pos, nxt, str(exc), op if framed else None)
                    seen_header = True
                    pos = nxt
        except _Refused as exc:
            out.truncated = True
            out.truncation_reason = str(exc)
        finally:
            self._notes()

    def _frame(self, buf, pos: int, end: int) -> tuple[int, int, int]:
        """``(opcode, body_start, body_end)`` of the record at ``pos``; :class:`_Damage` where the framing breaks."""
        if end - pos < 9:
            raise _Damage(f"file ends inside a record header at byte {pos} ({end - pos} of 9 bytes)")
        op, length = _RECORD_HEAD.unpack_from(buf, pos)
        if op == 0 or 0x0F < op < 0x80:
            raise _Damage(f"garbage from byte {pos} (opcode 0x{op:02x} is not an MCAP record)")
        body = pos + 9
        if length > self.limit:
            raise _Damage(f"{_OP_NAMES.get(op, 'record')} at byte {pos} declares {length} bytes, more than "
                          f"the {self.limit}-byte limit: garbage from there")
        if length > end - body:
            raise _Damage(f"{_OP_NAMES.get(op, 'record')} at byte {pos} declares {length} bytes, only "
                          f"{end - body} remain: ended mid-record")
        return op, body, body + length

    # --- damage -----------------------------------------------------------------------------------------------

    def _resync(self, pos: int, framed_end: int | None, damaged: int) -> int | None:
        """Where reading goes on after damage found at byte ``damaged`` (looking from ``pos``, which may be the
        start of the record before, when nothing checked its length): the end of the damaged record when its
        framing held and a sound record starts there; else the first sound record the scan finds before the next
        indexed chunk; else that chunk. Never the damaged record again. None: nothing sound follows."""
        if framed_end is not None and self._sound(framed_end):
            return framed_end
        i = bisect.bisect_right(self.chunk_offsets, pos)
        if i < len(self.chunk_offsets) and self.chunk_offsets[i] == damaged:
            i += 1                        # the damaged chunk is where the index points: the one after it
        indexed = self.chunk_offsets[i] if i < len(self.chunk_offsets) else None
        stop = indexed if indexed is not None else self.size
        found = self._scan(pos + 1, stop)
        if found == damaged:              # the damaged record itself looks sound from outside: past it
            found = self._scan(damaged + 1, stop)
        return found if found is not None else indexed

    def _scan(self, start: int, stop: int) -> int | None:
        """The first offset in ``[start, stop)`` where a sound record starts. Candidates are found with numpy: an
        opcode byte 1..15 followed by a length whose top three bytes are zero (< 1 TiB); compressed data holds one
        in ~3e8 bytes."""
        import numpy as np

        buf, size = self.buf, self.size
        a = start
        while a < stop and size - a >= 9:
            b = min(stop, a + _SCAN_WINDOW)
            n = b - a
            window = np.frombuffer(buf, dtype=np.uint8, count=min(size, b + 8) - a, offset=a)
            n = min(n, len(window) - 8)
            if n <= 0:
                return None
            ops = window[:n]
            hits = np.flatnonzero((ops >= 1) & (ops <= 0x0F) & (window[6:6 + n] == 0) & (window[7:7 + n] == 0)
                                  & (window[8:8 + n] == 0))
            for i in hits:
                p = a + int(i)
                if self._sound(p):
                    return p
            a += n
        return None

    def _sound(self, p: int) -> bool:
        """Whether a record that can be read starts at ``p``: it fits; a chunk has a consistent header; a message
        (only where the file is unchunked: in a chunked file it would be one from inside an uncompressed chunk) is
        on a known channel; any other record is followed by another that fits, or by the end of the file."""
        buf, size = self.buf, self.size
        if size - p < 9:
            return False
        op, length = _RECORD_HEAD.unpack_from(buf, p)
        body = p + 9
        if not 1 <= op <= 0x0F or length > size - body or length > self.limit:
            return False
        if op == _OP_CHUNK:
            return self._chunk_header_sound(body, length)
        if op == _OP_MESSAGE:
            if self.chunked or length < _MESSAGE_HEAD.size:
                return False
            (channel,) = _U16.unpack_from(buf, body)
            if channel not in self.topics and channel not in self.summary_channels:
                return False
        if op == _OP_FOOTER:
            return length == 20 and buf[body + 20:body + 28] == MCAP_MAGIC
        nxt = body + length
        if nxt == size:
            return True
        if size - nxt < 9:
            return False
        op2, length2 = _RECORD_HEAD.unpack_from(buf, nxt)
        return 1 <= op2 <= 0x0F and length2 <= size - nxt - 9

    def _chunk_header_sound(self, body: int, length: int) -> bool:
        buf = self.buf
        if length < _CHUNK_HEAD.size + 4 + 8:
            return False
        t0, t1, _, _ = _CHUNK_HEAD.unpack_from(buf, body)
        (n,) = _U32.unpack_from(buf, body + _CHUNK_HEAD.size)
        if t0 > t1 or n > 4 or bytes(buf[body + 32:body + 32 + n]) not in _COMPRESSIONS:
            return False
        (records,) = _U64.unpack_from(buf, body + 32 + n)
        return records == length - 40 - n

    def _hole(self, start: int, end: int, reason: str, op: int | None) -> None:
        """Record the skipped span ``[start, end)``; one that follows the last with no message read between (a run
        of damaged chunks) is the same hole."""
        out = self.out
        kind = "metadata" if op == _OP_METADATA and start not in self.chunk_starts else "data"
        index = [(t0, t1) for off, _, t0, t1 in self.chunk_index if start <= off < end]
        holes = out.holes
        if holes and self.messages_at_hole == out.messages and holes[-1].kind == kind == "data":
            last = holes[-1]
            last.end_byte = end
            last.records += 1
            if index:
                last.lost_first_ns = min([t for t, _ in index] + ([last.lost_first_ns] if last.lost_first_ns
                                                                   is not None else []))
                last.lost_last_ns = max([t for _, t in index] + ([last.lost_last_ns] if last.lost_last_ns
                                                                 is not None else []))
            return
        hole = Hole(start_byte=start, end_byte=end, reason=reason, kind=kind, before_ns=self.last_ns)
        if index:
            hole.lost_first_ns = min(t for t, _ in index)
            hole.lost_last_ns = max(t for _, t in index)
        holes.append(hole)
        self.messages_at_hole = out.messages
        if kind == "data":
            self.open_hole = hole

    def _notes(self) -> None:
        out = self.out
        if self.orphans:
            out.notes.append(f"{self.orphans} messages on channels whose Channel record is lost were skipped")
        if self.duplicates:
            out.notes.append(f"{self.duplicates} exact duplicate messages dropped (a chunk written twice?)")

    def put_in_order(self) -> None:
        """Sort every channel by log time (stable: messages of one time keep their file order); say how many
        stepped back."""
        out = self.out
        lists = [*out.raw.values(), out.events, *out.samples.values(), *out.other.values()]
        back = 0
        for items in lists:
            steps = sum(1 for a, b in zip(items, items[1:]) if b[0] < a[0])
            if steps:
                back += steps
                items.sort(key=itemgetter(0))
        if back:
            out.notes.append(f"messages out of log-time order at {back} places (chunks swapped?): put in log-time "
                             f"order")

    # --- the summary ------------------------------------------------------------------------------------------

    def _read_summary(self, buf, size: int) -> None:
        """Schemas, channels and chunk indexes from the summary, when the footer and its CRC are sound: they find
        the chunks after damage, the time range a damaged chunk held, and a channel whose record was lost."""
        f = size - len(MCAP_MAGIC) - _FOOTER_SIZE
        if f < len(MCAP_MAGIC) or buf[size - len(MCAP_MAGIC):size] != MCAP_MAGIC:
            return
        op, length = _RECORD_HEAD.unpack_from(buf, f)
        if op != _OP_FOOTER or length != 20:
            return
        summary_start, _offsets_start, crc = struct.unpack_from("<QQI", buf, f + 9)
        if not len(MCAP_MAGIC) < summary_start <= f:
            return
        if crc and zlib.crc32(buf[summary_start:f + 9 + 16]) != crc:
            return
        pos = summary_start
        try:
            while pos < f:
                op, start, end = self._frame(buf, pos, f)
                if op == _OP_SCHEMA:
                    (schema_id,) = _U16.unpack_from(buf, start)
                    name, p = _string(buf, start + 2, end)
                    encoding, p = _string(buf, p, end)
                    data, _ = _bytes(buf, p, end)
                    self.summary_schemas[schema_id] = ChannelSchema(name, encoding, data)
                elif op == _OP_CHANNEL:
                    channel_id, schema_id = struct.unpack_from("<HH", buf, start)
                    topic, p = _string(buf, start + 4, end)
                    encoding, _ = _string(buf, p, end)
                    self.summary_channels[channel_id] = (schema_id, topic, encoding)
                elif op == _OP_CHUNK_INDEX:
                    t0, t1, offset, chunk_length = _CHUNK_INDEX_HEAD.unpack_from(buf, start)
                    if len(MCAP_MAGIC) < offset < summary_start:
                        self.chunk_index.append((offset, chunk_length, t0, t1))
                pos = end
        except (_Damage, struct.error, UnicodeDecodeError):
            pass
        self.chunk_index.sort()
        self.chunk_offsets = [c[0] for c in self.chunk_index]
        self.chunk_starts = frozenset(self.chunk_offsets)
        self.chunked = bool(self.chunk_index)

    # --- records ----------------------------------------------------------------------------------------------

    def _record(self, buf, op: int, start: int, end: int, in_chunk: bool = False) -> None:
        try:
            if op == _OP_MESSAGE:
                if self.chunked and not in_chunk:     # e.g. a MessageIndex whose opcode was hit
                    raise _Damage(f"Message record at byte {start - 9} outside any chunk of a chunked file")
                self._message(buf, start, end, in_chunk)
            elif op == _OP_CHANNEL:
                channel_id, schema_id = struct.unpack_from("<HH", buf, start) if end - start >= 4 else (None, None)
                if channel_id is None:
                    raise _Damage(f"Channel record at byte {start - 9} is too short")
                topic, pos = _string(buf, start + 4, end)
                encoding, pos = _string(buf, pos, end)
                _string_map(buf, pos, end)
                known = self.summary_channels.get(channel_id)
                if known is not None and known != (schema_id, topic, encoding):
                    # the summary's copy is under the footer's CRC; this one has no check of its own
                    self.out.notes.append(f"the Channel record at byte {start - 9} ({topic!r}) differs from the "
                                          f"summary's copy ({known[1]!r}), which is used")
                    schema_id, topic, encoding = known
                if schema_id != 0 and schema_id not in self.schemas and schema_id not in self.summary_schemas:
                    raise _Damage(f"Channel {topic!r} at byte {start - 9} names schema {schema_id}, never defined")
                self._define_channel(channel_id, schema_id, topic, encoding)
            elif op == _OP_SCHEMA:
                if end - start < 2:
                    raise _Damage(f"Schema record at byte {start - 9} is too short")
                (schema_id,) = _U16.unpack_from(buf, start)
                name, pos = _string(buf, start + 2, end)
                encoding, pos = _string(buf, pos, end)
                data, _ = _bytes(buf, pos, end)
                schema = ChannelSchema(name, encoding, data)
                known = self.summary_schemas.get(schema_id)
                if known is not None and known != schema:
                    self.out.notes.append(f"the Schema record at byte {start - 9} ({name!r}) differs from the "
                                          f"summary's copy ({known.name!r}), which is used")
                    schema = known
                self.schemas[schema_id] = schema
            elif op == _OP_METADATA:
                name, pos = _string(buf, start, end)
                meta, _ = _string_map(buf, pos, end)
                if name == METADATA_NAME:
                    self.out.metadata.update(meta)
            elif op == _OP_CHUNK:
                self._chunk(buf, start, end)
        except (struct.error, UnicodeDecodeError) as exc:
            raise _Damage(f"{_OP_NAMES.get(op, 'record')} at byte {start - 9} is malformed ({exc})") from None

    def _define_channel(self, channel_id: int, schema_id: int, topic: str, encoding: str) -> None:
        self.topics[channel_id] = topic
        info = self.out.channels.get(topic)
        if info is None:          # a topic defined twice (two writers' files joined) is one channel here
            schema = self.schemas.get(schema_id) or self.summary_schemas.get(schema_id)
            info = self.out.channels[topic] = ChannelInfo(topic, encoding, schema)
        self.infos[channel_id] = info

    def _message(self, buf, start: int, end: int, in_chunk: bool) -> None:
        if end - start < _MESSAGE_HEAD.size:
            raise _Damage(f"Message at byte {start - 9} is shorter than a message header")
        channel_id, sequence, log_time, _publish_time = _MESSAGE_HEAD.unpack_from(buf, start)
        topic = self.topics.get(channel_id)
        if topic is None:
            known = self.summary_channels.get(channel_id)
            if known is not None:          # its Channel record was lost; the summary has a copy
                schema_id, topic, encoding = known
                self._define_channel(channel_id, schema_id, topic, encoding)
            elif in_chunk:                 # a sound chunk: only this message cannot be placed
                self.orphans += 1
                return
            else:
                raise _Damage(f"Message at byte {start - 9} is on channel {channel_id}, never defined: "
                              f"garbage from there")
        data = bytes(buf[start + _MESSAGE_HEAD.size:end])
        last = self.last_time.get(channel_id)
        if last is not None and log_time < last:
            self.disorder = True
        self.last_time[channel_id] = log_time
        if self.dedupe:
            key = (channel_id, sequence, log_time, data)
            if key in self.seen:
                self.duplicates += 1
                return
            self.seen.add(key)
        out = self.out
        out.messages += 1
        self.last_ns = log_time
        if self.open_hole is not None:
            self.open_hole.after_ns = log_time
            self.open_hole = None
        self.infos[channel_id].messages += 1
        if out.first_log_time_ns is None or log_time < out.first_log_time_ns:
            out.first_log_time_ns = log_time
        if out.last_log_time_ns is None or log_time > out.last_log_time_ns:
            out.last_log_time_ns = log_time
        if topic.startswith(RAW_TOPIC_PREFIX):
            out.raw.setdefault(topic[len(RAW_TOPIC_PREFIX):], []).append((log_time, data))
        elif topic == EVENTS_TOPIC:
            out.events.append((log_time, _json_or_raw(data)))
        elif not self.keep_decoded:
            out.other_messages += 1
        elif topic.startswith(SAMPLES_TOPIC_PREFIX):
            out.samples.setdefault(topic[len(SAMPLES_TOPIC_PREFIX):], []).append((log_time, _json_or_raw(data)))
        else:
            out.other_messages += 1
            out.other.setdefault(topic, []).append((log_time, data))

    def _chunk(self, buf, start: int, end: int) -> None:
        at = start - 9
        self.chunked = True
        if end - start < _CHUNK_HEAD.size:
            raise _Damage(f"Chunk at byte {at} is too short")
        _t0, _t1, uncompressed_size, crc = _CHUNK_HEAD.unpack_from(buf, start)
        compression, pos = _string(buf, start + _CHUNK_HEAD.size, end)
        if end - pos < 8:
            raise _Damage(f"Chunk at byte {at} is too short")
        (n,) = _U64.unpack_from(buf, pos)
        pos += 8
        if n > end - pos:
            raise _Damage(f"Chunk at byte {at} declares {n} bytes of records, only {end - pos} remain")
        limit = min(self.limit, CHUNK_UNCOMPRESSED_LIMIT)
        if uncompressed_size > limit:
            raise _Damage(f"Chunk at byte {at} declares {uncompressed_size} uncompressed bytes, more than the "
                          f"{limit >> 20} MiB a chunk may hold")
        if compression and self.decompressed + uncompressed_size > self.budget:
            raise _Refused(f"refused from byte {at} on: its chunks would decompress to more than "
                           f"{self.budget >> 20} MiB in all ({DECOMPRESSED_PER_FILE_BYTE}× the file's "
                           f"{self.size} bytes, at least {DECOMPRESSED_FLOOR >> 20} MiB): a decompression bomb?")
        compressed = bytes(buf[pos:pos + n])
        digest = hash(compressed)
        if digest in self.chunk_hashes:
            self.disorder = True           # a chunk written twice: the second pass drops its messages
        self.chunk_hashes.add(digest)
        if compression:
            self.decompressed += uncompressed_size
        data = _decompress(compression, compressed, uncompressed_size, at)
        if data is None:
            self.out.notes.append(f"a chunk compressed with {compression!r} was skipped: install "
                                  f"{'zstandard' if compression == 'zstd' else compression} to read it")
            return
        if len(data) != uncompressed_size:
            raise _Damage(f"Chunk at byte {at} holds {len(data)} bytes, declares {uncompressed_size}")
        if crc != 0 and zlib.crc32(data) != crc:
            raise _Damage(f"Chunk at byte {at} fails its CRC")
        # the contents are checked; the record's own length only when its records fill it exactly
        verified = pos + n == end and (crc != 0 or compression == "lz4"
                                       or (compression == "zstd" and _zstd_checksummed(compressed)))
        p, stop = 0, len(data)
        while p < stop:
            if stop - p < 9:
                raise _Damage(f"Chunk at byte {at}: its records end inside a record header at byte {p}")
            op, length = _RECORD_HEAD.unpack_from(data, p)
            if op == 0 or 0x0F < op < 0x80 or length > stop - p - 9:
                raise _Damage(f"Chunk at byte {at}: garbage at byte {p} of its records")
            if op in (_OP_MESSAGE, _OP_CHANNEL, _OP_SCHEMA):
                self._record(data, op, p + 9, p + 9 + length, in_chunk=True)
            p += 9 + length
        self.chunk_verified = verified


def _zstd_checksummed(frame: bytes) -> bool:
    import zstandard

    try:
        return bool(zstandard.get_frame_parameters(frame).has_checksum)
    except zstandard.ZstdError:
        return False


def _prefixed(buf, pos: int, end: int, what: str) -> tuple[int, int]:
    """The ``[start, stop)`` of a field that a u32 byte length prefixes at ``pos`` (``what`` names it in the damage
    text when the length or the field runs past its record's ``end``)."""
    if end - pos < 4:
        raise _Damage(f"{what} length at byte {pos} runs past its record")
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if n > end - pos:
        raise _Damage(f"{what} at byte {pos} declares {n} bytes, only {end - pos} left in its record")
    return pos, pos + n


def _string(buf, pos: int, end: int) -> tuple[str, int]:
    start, stop = _prefixed(buf, pos, end, "string")
    return bytes(buf[start:stop]).decode("utf-8"), stop


def _bytes(buf, pos: int, end: int) -> tuple[bytes, int]:
    start, stop = _prefixed(buf, pos, end, "byte array")
    return bytes(buf[start:stop]), stop


def _string_map(buf, pos: int, end: int) -> tuple[dict[str, str], int]:
    pos, stop = _prefixed(buf, pos, end, "map")
    out = {}
    while pos < stop:
        key, pos = _string(buf, pos, stop)
        value, pos = _string(buf, pos, stop)
        out[key] = value
    return out, stop


def _decompress(compression: str, data: bytes, uncompressed_size: int, at: int) -> bytes | None:
    """Chunk records, never more than ``uncompressed_size`` bytes; None when the codec is not installed."""
    if compression == "":
        return data
    try:
        if compression == "zstd":
            import zstandard

            # max_output_size bounds only a frame that does not say its size: one that says more is damage
            declared = zstandard.frame_content_size(data)
            if declared > uncompressed_size:
                raise _Damage(f"Chunk at byte {at}: its zstd frame declares {declared} bytes, the chunk "
                              f"{uncompressed_size}")
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=uncompressed_size)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=uncompressed_size)
    except ImportError:
        return None
    except _Damage:
        raise
    except Exception as exc:  # noqa: BLE001 - a codec's own error type on damaged data
        raise _Damage(f"Chunk at byte {at} does not decompress as {compression} ({type(exc).__name__}: "
                      f"{str(exc)[:80]})") from None
    raise _Damage(f"Chunk at byte {at}: compression {compression!r} is not an MCAP compression")
