"""The writer of a session: raw reads, events, decoded samples and any channel's messages to an MCAP file, from any
thread, with a flush thread so that a killed process loses at most the last fraction of a second."""
from __future__ import annotations

import errno
import json
import os
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from imurig.drivers.recording.codec import (EVENT_SCHEMA, EVENTS_TOPIC, METADATA_NAME, RAW_TOPIC_PREFIX,
                                            SAMPLE_SCHEMA, SAMPLES_TOPIC_PREFIX, ChannelSchema, _sample_json_text,
                                            sample_json_bytes)
from imurig.drivers.recording.mcap_stream import CHUNK_BYTES, DEFAULT_COMPRESSION, _compressor, _McapStream, _OpenChunk
from imurig.errors import InputError

if TYPE_CHECKING:
    from imurig.drivers.sample import Sample

#: What a failing file raises: OSError (disk full, I/O error, removed), ValueError (file object closed underneath).
_FILE_ERRORS = (OSError, ValueError)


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
        self._raw_topics: dict[str, str] = {}      # port -> its raw topic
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
        """Record the bytes of one ``read()`` from ``port``, received at host monotonic time ``rx_time_s`` (s).

        Called once per read of every port (the live readers): one message appended under one take of the lock,
        what :meth:`_add_many` does for one, with the port's channel looked up once."""
        topic = self._raw_topics.get(port)
        if topic is None:
            topic = self._raw_topics[port] = RAW_TOPIC_PREFIX + port.strip("/")
        log_time_ns = int(round(rx_time_s * 1e9)) + self._wall_minus_mono_ns
        with self._lock:
            if self._closed:
                self.dropped_after_close += 1
                return
            if self.error is not None:
                self.dropped_after_error += 1
                return
            try:
                channel = self._channels.get(topic) or self._channel(topic, "application/octet-stream",
                                                                     self._raw_schema)
                pending = self._writer.message(channel, self._sequence, log_time_ns, bytes(data))
                self._sequence += 1
                self.messages += 1
                self._dirty = True
                self._after_add(pending)
            except _FILE_ERRORS as exc:
                self._latch(exc)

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
                if not isinstance(log_times_ns, (list, tuple)):
                    log_times_ns = list(log_times_ns)
                pending = self._writer.messages(channel, self._sequence, log_times_ns, datas)
                done = len(datas)
                self._sequence += done
                self.messages += done
                self._dirty = True
                self._after_add(pending)
            except _FILE_ERRORS as exc:
                self._latch(exc)

    def _after_add(self, pending: int) -> None:
        """After messages were appended (``_lock`` held; ``pending`` bytes in the open chunk): the flush thread
        writes every interval, so here only if it is late (or there is none), or a full chunk is handed to it."""
        now = time.monotonic()
        if now - self._last_flush >= self._inline_flush_s:
            self._flush_locked(now)
        elif pending >= self._chunk_bytes:
            if self._flusher is not None and pending < 4 * self._chunk_bytes:
                self._wake.set()              # the flush thread compresses it, on the other core
            else:                             # no flush thread, or it cannot keep up: write it here
                chunk = self._writer.take_chunk()
                with self._file_lock:
                    self._writer.write_chunk(chunk)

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
