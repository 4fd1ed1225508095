"""Damaged recordings lose only what is damaged (issue 24, items 3-5): a flipped bit in a chunk, a bad byte in the
metadata, chunks written twice or swapped, a decompression bomb, a file with nothing left to recover."""
from __future__ import annotations

import io
import os
import struct
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st
from mcap.reader import make_reader

from _recording_helpers import PORT, bundled_chunks, write_with_sizes
from conftest import BUNDLED_LOG, ROOT, run_cli
from imurig.drivers.capture import decode_capture, open_capture, open_captures
from imurig.drivers.protocols import make_decoder
from imurig.drivers.recording import MCAP_MAGIC, read_recording, read_recording_bytes
from imurig.errors import InputError

#: the byte issue 24 found: inside the bundled log's third chunk (its second of data)
FLIPPED_BYTE = 295062


@lru_cache(maxsize=1)
def _intact():
    return read_recording(BUNDLED_LOG, keep_decoded=False)


def _flipped(tmp_path):
    data = bytearray(BUNDLED_LOG.read_bytes())
    data[FLIPPED_BYTE] ^= 0x01
    path = tmp_path / "flipped.mcap"
    path.write_bytes(data)
    return path


def _damaged_chunk():
    """The chunk index entry (mcap's own reader) of the chunk that holds :data:`FLIPPED_BYTE`."""
    with open(BUNDLED_LOG, "rb") as f:
        index = make_reader(f).get_summary().chunk_indexes
    (chunk,) = [c for c in index
                if c.chunk_start_offset <= FLIPPED_BYTE < c.chunk_start_offset + c.chunk_length]
    return chunk


def _decode(chunks):
    decoder = make_decoder("xsens", sensor_id=PORT)
    samples = [s for t, data in chunks for s in decoder.feed(data, t)]
    return samples + decoder.flush()


def test_a_flipped_bit_loses_only_its_chunk(tmp_path):
    """Every read outside the damaged chunk's time range is kept, and decodes to the samples those reads give in
    the intact file; the hole says where it is and which log times it lost."""
    chunk = _damaged_chunk()
    rec = read_recording(_flipped(tmp_path), keep_decoded=False)
    intact = _intact().raw[PORT]
    outside = [(t, d) for t, d in intact if not chunk.message_start_time <= t <= chunk.message_end_time]
    assert rec.raw[PORT] == outside
    assert len(intact) - len(outside) > 300                    # the chunk held ~5 s of reads
    (hole,) = rec.holes
    assert not rec.truncated and hole.kind == "data"
    assert hole.start_byte == chunk.chunk_start_offset < FLIPPED_BYTE < hole.end_byte
    assert (hole.lost_first_ns, hole.lost_last_ns) == (chunk.message_start_time, chunk.message_end_time)
    assert "zstd" in hole.reason and "checksum" in hole.reason
    # the samples: those of the intact file's reads outside the chunk, as the decoder gives them
    capture = open_capture(rec.path)
    t0 = intact[0][0]
    expected = _decode([((t - t0) * 1e-9, d) for t, d in outside])
    got = decode_capture(capture, make_decoder("xsens", sensor_id=PORT))
    assert [(s.t_s, s.gyro_rad_s) for s in got] == [(s.t_s, s.gyro_rad_s) for s in expected]
    assert len(got) > 50_000                                    # of 52,518 (was 1,477)
    origin = rec.first_log_time_ns                              # times in s from the recording's first message
    assert capture.notes[1].endswith(f"the messages logged from {(chunk.message_start_time - origin) * 1e-9:.3f} s "
                                     f"to {(chunk.message_end_time - origin) * 1e-9:.3f} s are lost")


def test_decode_convert_and_replay_report_the_hole_in_one_line(tmp_path):
    """One line per hole on stderr; convert's copy says what it lost, in its last line and its metadata."""
    path = _flipped(tmp_path)
    proc = run_cli("decode", str(path), "-o", str(tmp_path / "f.csv"))
    holes = [line for line in proc.stderr.splitlines() if "hole at bytes" in line]
    assert len(holes) == 1 and "5.171 s to 10.341 s are lost" in holes[0]
    rows = (tmp_path / "f.csv").read_text().count("\n") - 1
    assert rows > 50_000 and f"{rows} gyro samples written" in proc.stderr
    out = tmp_path / "copy.mcap"
    proc = run_cli("convert", str(path), "-o", str(out))
    assert sum("hole at bytes" in line for line in proc.stderr.splitlines()) == 1
    assert "not a whole copy: the messages of 1 hole" in proc.stderr
    copy = read_recording(out)
    assert "hole at bytes" in copy.metadata["converted_from_damaged_file"]
    assert len(copy.raw[PORT]) == len(read_recording(path).raw[PORT]) and not copy.damaged
    # replay prints the notes of each channel's capture (cli/commands/replay.py), which open_captures gives it
    (capture,) = open_captures(path)
    assert sum("hole at bytes" in note for note in capture.notes) == 1


def test_a_bad_byte_in_the_metadata_loses_only_the_metadata(tmp_path):
    with open(BUNDLED_LOG, "rb") as f:
        (index,) = make_reader(f).get_summary().metadata_indexes
    data = bytearray(BUNDLED_LOG.read_bytes())
    data[index.offset + index.length // 2] = 0xFF           # not UTF-8: the record does not parse
    path = tmp_path / "meta.mcap"
    path.write_bytes(data)
    rec = read_recording(path)
    intact = read_recording(BUNDLED_LOG)
    assert rec.messages == intact.messages and rec.raw == intact.raw and rec.other == intact.other
    assert rec.metadata == {} and intact.metadata
    (hole,) = rec.holes
    assert hole.kind == "metadata" and (hole.start_byte, hole.end_byte) == (index.offset, index.offset + index.length)
    line = rec.damage_lines()[0]
    assert "metadata" in line and "is lost; no message is lost with it" in line
    proc = run_cli("decode", str(path), "-o", str(tmp_path / "m.csv"))    # the protocol is in the open event
    assert "52518 gyro samples written" in proc.stderr and "metadata" in proc.stderr


def _one_read_chunks(tmp_path, n=40):
    """A recording of ``n`` reads, each its own chunk: (file bytes, reads, where each chunk's records end)."""
    path = tmp_path / "small.mcap"
    chunks = bundled_chunks()[:n]
    sizes = write_with_sizes(path, chunks)
    return path.read_bytes(), chunks, sizes


def test_a_chunk_written_twice_gives_each_read_once(tmp_path):
    data, chunks, sizes = _one_read_chunks(tmp_path)
    original = read_recording_bytes(data).raw[PORT]
    for i in (5, 20):
        piece = data[sizes[i - 1]:sizes[i]]
        for twice in (data[:sizes[i]] + piece + data[sizes[i]:],                      # right after itself
                      data[:sizes[i + 10]] + piece + data[sizes[i + 10]:]):           # later on
            rec = read_recording_bytes(twice)
            assert rec.raw[PORT] == original and rec.messages == len(original)
            assert "1 exact duplicate messages dropped" in rec.describe()


def test_swapped_chunks_are_read_in_log_time_order(tmp_path):
    data, chunks, sizes = _one_read_chunks(tmp_path)
    original = read_recording_bytes(data).raw[PORT]
    a, b, c = sizes[9], sizes[10], sizes[11]
    swapped = data[:a] + data[b:c] + data[a:b] + data[c:]
    rec = read_recording_bytes(swapped)
    assert rec.raw[PORT] == original
    assert "out of log-time order" in rec.describe() and not rec.damaged
    path = tmp_path / "swapped.mcap"
    path.write_bytes(swapped)
    capture = open_capture(path)
    times = [t for t, _ in capture.chunks]
    assert times == sorted(times) and any("out of log-time order" in n for n in capture.notes)


def _frame(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _text(s: str) -> bytes:
    return struct.pack("<I", len(s)) + s.encode()


def _bomb(chunks: int, each: int) -> bytes:
    """A valid MCAP whose chunks each decompress to ``each`` bytes (one raw read of zeros), zstd-compressed to a
    few KB."""
    import zstandard

    out = bytearray(MCAP_MAGIC)
    out += _frame(0x01, _text("") + _text("bomb"))
    out += _frame(0x04, struct.pack("<HH", 1, 0) + _text(f"/raw/{PORT}") + _text("application/octet-stream")
                  + struct.pack("<I", 0))
    zeros = bytes(1 << 20)
    for k in range(chunks):
        payload = each - 31
        head = struct.pack("<BQHIQQ", 0x05, 22 + payload, 1, k, 10**18 + k, 10**18 + k)
        z = zstandard.ZstdCompressor(level=1).compressobj()
        parts = [z.compress(head)]
        for at in range(0, payload, len(zeros)):
            parts.append(z.compress(zeros[:payload - at]))
        parts.append(z.flush())
        compressed = b"".join(parts)
        body = struct.pack("<QQQI", 10**18 + k, 10**18 + k, each, 0) + _text("zstd") \
            + struct.pack("<Q", len(compressed)) + compressed
        out += _frame(0x06, body)
    return bytes(out)


@pytest.fixture(scope="module")
def bomb_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("bomb") / "bomb.mcap"
    path.write_bytes(_bomb(8, 256 << 20))            # 8 chunks of 256 MiB: 2 GiB from a few tens of KB
    return path


def test_a_decompression_bomb_is_refused_in_one_line_under_1_GB(bomb_file):
    """``imurig decode`` of the bomb in a child process: exit 1, one line, peak memory (the child's own maxrss,
    from wait4) under 1 GB. The child's address space is capped at 4 GB so that a reader without the bound fails
    the test rather than the machine."""
    assert bomb_file.stat().st_size < 200_000

    def cap():
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))

    proc = subprocess.Popen([sys.executable, "-m", "imurig.cli", "decode", str(bomb_file)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=cap)
    stdout, stderr = proc.stdout.read(), proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    peak_kib = usage.ru_maxrss
    assert peak_kib < 1 << 20, f"peak {peak_kib} KiB"             # 2.5 GB before the bound (8 chunks)
    assert proc.returncode == 1, (stdout, stderr)
    assert len(stderr.strip().splitlines()) == 1, stderr
    assert "damaged" in stderr and "64 MiB a chunk may hold" in stderr and "Traceback" not in stderr


def test_chunks_under_the_chunk_limit_are_bounded_by_the_files_size():
    """Chunks of 48 MiB each (under the per-chunk limit) from a few KB: the first is read, the rest refused with
    one reason, before they are decompressed."""
    data = _bomb(3, 48 << 20)
    rec = read_recording_bytes(data)
    assert len(rec.raw[PORT]) == 1 and len(rec.raw[PORT][0][1]) == (48 << 20) - 31
    assert rec.truncated and "decompression bomb" in rec.truncation_reason and "64 MiB in all" in rec.truncation_reason


def test_convert_of_an_unrecoverable_file_writes_nothing(tmp_path):
    data = BUNDLED_LOG.read_bytes()
    with open(BUNDLED_LOG, "rb") as f:
        first = make_reader(f).get_summary().chunk_indexes[0].chunk_start_offset
    dead = tmp_path / "dead.mcap"
    dead.write_bytes(data[:first] + bytes(5000))          # header, schemas, channels, metadata; then zeros
    for out in ("out.mcap", "out.csv"):
        proc = run_cli("convert", str(dead), "-o", str(tmp_path / out), check=False)
        assert proc.returncode == 1 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert "damaged" in proc.stderr and f"from byte {first}" in proc.stderr
        assert not (tmp_path / out).exists()
    with pytest.raises(InputError, match=f"damaged and no raw read could be recovered: damaged from byte {first}"):
        open_capture(dead)


@lru_cache(maxsize=1)
def _forty():
    """40 real reads, one chunk each, closed with its summary: (file bytes, reads, each chunk's byte span)."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "forty.mcap"
        write_with_sizes(path, bundled_chunks()[:40])
        data = path.read_bytes()
    reads = read_recording_bytes(data).raw[PORT]
    index = make_reader(io.BytesIO(data)).get_summary().chunk_indexes
    spans = [(c.chunk_start_offset, c.chunk_start_offset + c.chunk_length) for c in index]
    assert len(reads) == len(spans) == 40
    return data, reads, spans


@settings(max_examples=400, deadline=None, database=None)
@given(st.data())
def test_a_bad_byte_anywhere_costs_at_most_the_chunk_it_is_in(draw):
    """Any byte after the magic changed to any other value: every read of every other chunk is kept, in order,
    and no read comes back altered."""
    data, reads, spans = _forty()
    at = draw.draw(st.integers(len(MCAP_MAGIC), len(data) - 1), label="byte")
    bad = bytearray(data)
    bad[at] ^= draw.draw(st.integers(1, 255), label="xor")
    rec = read_recording_bytes(bytes(bad))
    got = rec.raw.get(PORT, [])
    hit = {i for i, (a, b) in enumerate(spans) if a <= at < b}
    assert [r for i, r in enumerate(reads) if i not in hit] == [r for r in got if reads.index(r) not in hit]
    assert all(r in reads for r in got) and got == sorted(got, key=lambda r: r[0])
    assert len(got) == len(reads) or rec.damaged                 # a read lost is never lost silently


@pytest.mark.parametrize("opcode", [op for op in range(1, 16) if op != 0x06])
def test_a_chunk_whose_opcode_is_damaged_is_a_hole_where_the_index_has_a_chunk(opcode):
    """A damaged opcode byte can turn a chunk into another record that frames as well (0x06 -> 0x07, a
    MessageIndex, by one flipped bit): where the summary's index has a chunk, that is a hole of data, said with the
    times its messages had, not a record passed over in silence (hypothesis found byte 7730 ^ 1 of this file)."""
    data, reads, spans = _forty()
    lost = len(spans) // 2
    at = spans[lost][0]
    bad = bytearray(data)
    bad[at] = opcode
    rec = read_recording_bytes(bytes(bad))
    assert rec.raw[PORT] == [r for i, r in enumerate(reads) if i != lost]
    (hole,) = rec.holes
    assert (hole.kind, hole.start_byte, hole.end_byte) == ("data", at, spans[lost][1])
    assert hole.lost_first_ns == reads[lost][0] and rec.lost_messages


@pytest.mark.parametrize("damage", ["flipped bit", "length field"])
def test_without_a_summary_the_scan_finds_the_next_chunk(tmp_path, damage):
    """A file cut before its summary (a crash) has no chunk index: after the damaged chunk, the scan finds the next
    one, whether the chunk's framing held (a flipped bit in its data) or not (its length overwritten)."""
    chunk = _damaged_chunk()
    whole = BUNDLED_LOG.read_bytes()
    (summary_start,) = struct.unpack_from("<Q", whole, len(whole) - len(MCAP_MAGIC) - 20)   # the Footer's field
    data = bytearray(whole[:summary_start])
    if damage == "flipped bit":
        data[FLIPPED_BYTE] ^= 0x01
    else:
        data[chunk.chunk_start_offset + 1:chunk.chunk_start_offset + 9] = struct.pack("<Q", 2 ** 40)
    rec = read_recording_bytes(bytes(data))
    intact = _intact().raw[PORT]
    assert rec.raw[PORT] == [(t, d) for t, d in intact
                             if not chunk.message_start_time <= t <= chunk.message_end_time]
    (hole,) = rec.holes
    assert hole.start_byte == chunk.chunk_start_offset
    assert hole.end_byte == chunk.chunk_start_offset + chunk.chunk_length + chunk.message_index_length \
        or hole.end_byte == chunk.chunk_start_offset + chunk.chunk_length
    assert hole.lost_first_ns is None                         # no index: the neighbours bound what was lost
    assert hole.before_ns <= chunk.message_start_time and hole.after_ns >= chunk.message_end_time
    assert rec.truncated and "between" in rec.damage_lines()[0]
