"""Shared by the recording, replay, capture and fuzz tests: real byte chunks, and recordings made from them."""
from __future__ import annotations

import inspect
import os
from functools import lru_cache
from pathlib import Path

import numpy as np
from mcap.reader import SeekingReader, make_reader

from conftest import BUNDLED_LOG

from imurig.drivers.recording import read_recording

PORT = "ttyUSB0"
#: a MessageIndex record of one channel and one message (MCAP spec: opcode 1, length 8, channel 2, array length 4,
#: one 16-byte entry): what follows each one-read chunk of :func:`write_with_sizes`
ONE_MESSAGE_INDEX = 1 + 8 + 2 + 4 + 16


@lru_cache(maxsize=1)
def bundled_chunks() -> tuple[tuple[float, bytes], ...]:
    """The raw reads of the bundled BROAD/Xsens recording as ``(t_s from the first read, bytes)``."""
    raw = read_recording(BUNDLED_LOG).raw[PORT]
    t0 = raw[0][0]
    return tuple(((t - t0) * 1e-9, data) for t, data in raw)


def write_with_sizes(path: Path, chunks, metadata: dict | None = None, t0_s: float = 1000.0) -> list[int]:
    """Record ``chunks`` to ``path``, flushing after each, and return the file size after each write.

    A flush writes the open chunk, so each read is one chunk followed by its message index: the sizes are where
    each read's records end on disk, found from the file system rather than from the reader under test (the
    chunk itself ends :data:`ONE_MESSAGE_INDEX` bytes before).
    """
    from imurig.drivers.recording import RecordingWriter

    sizes = []
    with RecordingWriter(path, metadata=metadata or {"protocol": "xsens", "port": PORT}, flush_thread=False) as w:
        for t, data in chunks:
            w.write_raw(PORT, data, t0_s + t)
            w.flush()
            sizes.append(os.path.getsize(path))
    return sizes


_JSON_TYPES = {"number": (int, float), "integer": (int,), "string": (str,), "array": (list,), "object": (dict,)}


def check_json_schema(obj, schema: dict, where: str = "") -> None:
    """Assert ``obj`` fits the subset of JSON Schema that imurig's schemas use (type, properties, items,
    required, minItems/maxItems)."""
    kinds = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
    if obj is None:
        assert "null" in kinds, f"{where}: null is not {kinds}"
        return
    kind = next((k for k in kinds if k != "null" and isinstance(obj, _JSON_TYPES[k])), None)
    assert kind is not None and not isinstance(obj, bool), f"{where}: {obj!r} is not {kinds}"
    if kind == "object":
        for key in schema.get("required", ()):
            assert key in obj, f"{where}: missing required {key!r}"
        for key, value in obj.items():
            if key in schema.get("properties", {}):
                check_json_schema(value, schema["properties"][key], f"{where}.{key}")
    if kind == "array":
        assert schema.get("minItems", 0) <= len(obj) <= schema.get("maxItems", len(obj)), f"{where}: length"
        for i, item in enumerate(obj):
            check_json_schema(item, schema["items"], f"{where}[{i}]")


FILE_FAILURES = ("disk full", "removed", "closed")


def fail_file(writer, how: str) -> None:
    """Make the file under a live RecordingWriter fail as it would for real.

    ``"disk full"`` points the writer's file descriptor at ``/dev/full``, so every later write gets ENOSPC from
    the kernel; ``"removed"`` deletes the file (writes still succeed, into an inode nobody can open again);
    ``"closed"`` closes the writer's file object underneath it.
    """
    if how == "disk full":
        full = os.open("/dev/full", os.O_WRONLY)
        try:
            os.dup2(full, writer._file.fileno())
        finally:
            os.close(full)
    elif how == "removed":
        os.remove(writer.path)
    elif how == "closed":
        with writer._lock:                  # not in the middle of one of its writes
            writer._file.close()
    else:
        raise ValueError(f"unknown failure {how!r}")


def _range(method, start_ns: int, end_ns: int) -> dict:
    """The keywords of a read of ``start_ns <= log_time < end_ns`` (the names of the mcap version installed)."""
    if "starting_at" in inspect.signature(method).parameters:
        return dict(starting_at=start_ns, ending_before=end_ns)
    return dict(start_time=start_ns, end_time=end_ns)


def time_ranged(reader: SeekingReader, start_ns: int, end_ns: int):
    """Messages with ``start_ns <= log_time < end_ns`` by the reader's indexed time-ranged read."""
    return list(reader.iter_messages(**_range(reader.iter_messages, start_ns, end_ns)))


def check_indexed(path: Path, expected_messages: int | None = None) -> int:
    """mcap's ``make_reader`` reads ``path`` through its summary: chunk indexes cover every message, the message
    count is the statistics', and a time-ranged read returns exactly the messages in that range. Returns the
    message count."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert isinstance(reader, SeekingReader)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes, f"{path}: no chunk index"
        every = [(m.log_time, channel.id, m.sequence) for _, channel, m in reader.iter_messages()]
        assert len(every) == summary.statistics.message_count
        times = np.array([t for t, _, _ in every])
        assert np.all(np.diff(times) >= 0)
        if expected_messages is not None:
            assert len(every) == expected_messages
        assert summary.statistics.chunk_count == len(summary.chunk_indexes)
        t0, t1 = every[0][0], every[-1][0]
        for a, b in ((0.3, 0.4), (0.97, 1.01)):
            start, end = t0 + int(a * (t1 - t0)), t0 + int(b * (t1 - t0)) + (1 if b > 1 else 0)
            got = sorted((m.log_time, c.id, m.sequence) for _, c, m in time_ranged(reader, start, end))
            want = sorted(e for e in every if start <= e[0] < end)
            assert got == want and got, (path, a, b)
    if len(summary.chunk_indexes) >= 8:     # the read seeks: a tenth of the time reads about a tenth of the file
        with open(path, "rb") as raw:
            counting = _Counting(raw)
            list(time_ranged(make_reader(counting), t0 + int(0.45 * (t1 - t0)), t0 + int(0.55 * (t1 - t0))))
        assert counting.bytes_read < 0.4 * path.stat().st_size, (counting.bytes_read, path.stat().st_size)
    return len(every)


class _Counting:
    """A file that counts the bytes read through it."""

    def __init__(self, f) -> None:
        self.f = f
        self.bytes_read = 0

    def read(self, n: int = -1) -> bytes:
        data = self.f.read(n)
        self.bytes_read += len(data)
        return data

    def seek(self, offset: int, whence: int = 0) -> int:
        return self.f.seek(offset, whence)

    def tell(self) -> int:
        return self.f.tell()

    def seekable(self) -> bool:
        return True
