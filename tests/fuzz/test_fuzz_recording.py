"""Fuzzing the recording reader (hypothesis): no exception but InputError for a non-MCAP file, every message
before the first damaged byte recovered unchanged, nothing big allocated from a corrupt length, no hang."""
from __future__ import annotations

import struct
import tracemalloc
from functools import lru_cache

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _recording_helpers import PORT, bundled_chunks
from imurig.drivers.recording import MCAP_MAGIC, RecordingWriter, read_recording, read_recording_bytes
from imurig.errors import InputError

FUZZ = settings(max_examples=300, deadline=1000, database=None, suppress_health_check=[HealthCheck.too_slow])


@lru_cache(maxsize=1)
def _valid():
    """A small real recording (40 reads, an event, a sample) and where each message record ends."""
    import os
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "v.mcap")
        ends = []
        with RecordingWriter(path, metadata={"protocol": "xsens"}, flush_thread=False) as w:
            w.write_event("open", 1.0, port=PORT, protocol="xsens")
            ends.append(os.path.getsize(path))
            for t, data in bundled_chunks()[:40]:
                w.write_raw(PORT, data, 1.0 + t)
                w.flush()
                ends.append(os.path.getsize(path))
            w.write_sample("imu", {"t_s": 1.0, "flags": 0}, 2.0)
            w.flush()
            ends.append(os.path.getsize(path))
        with open(path, "rb") as f:
            return f.read(), tuple(ends)


@pytest.fixture(autouse=True, scope="module")
def _warm():
    """Build the valid file and read it once outside hypothesis's deadline (the first call writes a recording)."""
    read_recording_bytes(_valid()[0])


def _check_invariants(rec, data):
    assert rec.messages == (sum(len(v) for v in rec.raw.values()) + len(rec.events)
                            + sum(len(v) for v in rec.samples.values()) + rec.other_messages)
    assert 0 <= rec.recovered_bytes <= len(data) and rec.file_bytes == len(data)
    assert rec.truncated == bool(rec.truncation_reason)
    rec.describe()


@FUZZ
@given(st.binary(max_size=4096))
def test_any_bytes_after_the_magic(body):
    data = MCAP_MAGIC + body
    _check_invariants(read_recording_bytes(data), data)


@FUZZ
@given(st.binary(max_size=64))
def test_without_magic_only_input_error(data):
    if data.startswith(MCAP_MAGIC):
        return
    with pytest.raises(InputError, match="not an MCAP"):
        read_recording_bytes(data)


@st.composite
def _mutations(draw):
    """A list of edits (offset, kind, value) on the valid file: overwrite, insert, delete, cut, length field."""
    data, ends = _valid()
    n = draw(st.integers(1, 6))
    edits = []
    for _ in range(n):
        at = draw(st.integers(len(MCAP_MAGIC), len(data) - 1))
        kind = draw(st.sampled_from(["byte", "insert", "delete", "cut", "u64", "u32"]))
        value = draw(st.binary(min_size=1, max_size=16)) if kind in ("byte", "insert") else \
            draw(st.sampled_from([0, 1, 21, 22, 2 ** 31 - 1, 2 ** 32 - 1, 2 ** 63, 2 ** 64 - 1]))
        edits.append((at, kind, value))
    return edits


def _apply(data: bytes, edits) -> tuple[bytes, int]:
    """The edited file and the first offset where it differs from ``data``."""
    out = bytearray(data)
    for at, kind, value in edits:
        at = min(at, len(out))
        if kind == "byte":
            out[at:at + len(value)] = value
        elif kind == "insert":
            out[at:at] = value
        elif kind == "delete":
            del out[at:at + 1 + value % 64]
        elif kind == "cut":
            del out[at:]
        elif kind == "u64":
            out[at:at + 8] = struct.pack("<Q", value)
        else:
            out[at:at + 4] = struct.pack("<I", value & 0xFFFFFFFF)
    first = next((i for i, (a, b) in enumerate(zip(data, out)) if a != b), min(len(data), len(out)))
    return bytes(out), first


def _frame(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


@st.composite
def _records(draw, depth=0):
    """Well-framed records of any opcode with bodies that are random, or random inside a plausible layout."""
    op = draw(st.sampled_from(list(range(1, 16)) + [0x80, 0xFF]))
    layout = draw(st.sampled_from(["random", "message", "channel", "chunk"] if depth == 0 else
                                  ["random", "message", "channel"]))
    if layout == "message":
        op = 5
        body = struct.pack("<HIQQ", draw(st.integers(0, 3)), 0, draw(st.integers(0, 2 ** 64 - 1)), 0) + \
            draw(st.binary(max_size=32))
    elif layout == "channel":
        op = 4
        topic = draw(st.sampled_from([b"/raw/a", b"/events", b"/samples/x", b"", b"\xff\xfe"]))
        body = struct.pack("<HH", draw(st.integers(0, 3)), draw(st.integers(0, 3))) + \
            struct.pack("<I", len(topic)) + topic + draw(st.binary(max_size=24))
    elif layout == "chunk":
        op = 6
        inner = b"".join(draw(st.lists(_records(depth=1), max_size=4)))
        compression = draw(st.sampled_from([b"", b"zstd", b"lz4", b"xz"]))
        body = struct.pack("<QQQI", 0, 0, draw(st.sampled_from([len(inner), 0, 2 ** 40])), 0) + \
            struct.pack("<I", len(compression)) + compression + struct.pack("<Q", len(inner)) + inner
    else:
        body = draw(st.binary(max_size=48))
    return _frame(op, body)


@settings(max_examples=500, deadline=1000, database=None)
@given(st.lists(_records(), max_size=12), st.booleans())
def test_well_framed_records_with_random_contents(records, with_channel):
    data, ends = _valid()
    head = data[:ends[0]] if with_channel else data[:len(MCAP_MAGIC)] + _frame(1, bytes(8))
    damaged = head + b"".join(records)
    _check_invariants(read_recording_bytes(damaged), damaged)


@settings(max_examples=800, deadline=1000, database=None)
@given(_mutations())
def test_mutated_recording_keeps_every_message_before_the_damage(edits):
    data, ends = _valid()
    damaged, first = _apply(data, edits)
    rec = read_recording_bytes(damaged)
    _check_invariants(rec, damaged)
    whole = sum(1 for e in ends[1:41] if e <= first)        # raw reads whose record ended before the damage
    original = [d for _, d in bundled_chunks()[:40]]
    got = [d for _, d in rec.raw.get(PORT, [])]
    assert got[:whole] == original[:whole]


@settings(max_examples=60, deadline=2000, database=None)
@given(st.integers(9, 2000), st.sampled_from([2 ** 30, 2 ** 40, 2 ** 63, 2 ** 64 - 1]))
def test_corrupt_length_never_allocates(at, length):
    """Overwrite 8 bytes anywhere with a huge length: the peak of Python allocations stays near the file size."""
    data, _ = _valid()
    damaged = data[:at] + struct.pack("<Q", length) + data[at + 8:]
    tracemalloc.start()
    try:
        read_recording_bytes(damaged)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 3 * len(damaged) + (1 << 20)


@settings(max_examples=25, deadline=2000, database=None)
@given(st.binary(max_size=2048))
def test_files_on_disk(tmp_path_factory, body):
    path = tmp_path_factory.mktemp("fz") / "f.mcap"
    data, _ = _valid()
    path.write_bytes(data[:len(data) // 2] + body)
    _check_invariants(read_recording(path), path.read_bytes())
