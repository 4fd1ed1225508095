"""The Xsens decoder's runs: complete MTData2 messages of one layout read at once (numpy over the buffer) give
exactly what the message-by-message path gives, on real recorded bytes cut at random and corrupted (garbage,
flipped bytes, dropped bytes, counter and clock jumps), in samples, flags and statistics alike; and as blocks
(``feed_parts``) the same rows as the samples stacked."""
from __future__ import annotations

import random
import struct

import numpy as np
import pytest

from _serial_helpers import broad_chunks
from imurig.drivers.decoder import SMALL_RUN, Unwrapper, unwrap_many, unwrap_run
from imurig.drivers.sample import SampleBlock, samples_to_block
from imurig.drivers.xsens import (
    RUN_MIN,
    XDI_PACKET_COUNTER,
    XDI_RATE_OF_TURN,
    XDI_SAMPLE_TIME_FINE,
    XDI_STATUS_WORD,
    XsensDecoder,
    encode_mtdata2,
)


def _recorded() -> bytes:
    return b"".join(d for _, d in broad_chunks(1500))          # ~4500 frames of BROAD trial 07 as an MTi sent them


def _corrupted(data: bytes, seed: int) -> bytes:
    """``data`` with garbage inserted, bytes flipped and runs of bytes dropped, at random places."""
    rng = random.Random(seed)
    out = bytearray(data)
    for _ in range(40):
        at = rng.randrange(len(out))
        kind = rng.random()
        if kind < 0.3:
            out[at:at] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 60)))
        elif kind < 0.6:
            out[at] ^= 1 << rng.randrange(8)
        elif kind < 0.8:
            del out[at:at + rng.randrange(1, 80)]
        else:
            out[at:at] = b"\xfa\xff\x36"          # a false header
    return bytes(out)


def _reads(data: bytes, seed: int, most: int) -> list[bytes]:
    rng = random.Random(seed)
    cuts, pos = [], 0
    while pos < len(data):
        n = rng.randrange(1, most)
        cuts.append(data[pos:pos + n])
        pos += n
    return cuts


def _decode(reads: list[bytes], runs: bool, parts: bool = False):
    decoder = XsensDecoder(sensor_id="imu")
    decoder.runs = runs
    out, blocks = [], 0
    for i, data in enumerate(reads):
        if parts:
            got = decoder.feed_parts(data, 0.001 * i)
            blocks += sum(isinstance(p, SampleBlock) for p in got.parts)
            out += got.samples()
        else:
            out += decoder.feed(data, 0.001 * i)
    out += decoder.flush()
    return out, decoder.stats, blocks


@pytest.mark.parametrize("seed, most", [(1, 30), (2, 200), (3, 2000), (4, 20000)])
def test_runs_give_what_the_message_by_message_path_gives(seed, most):
    reads = _reads(_corrupted(_recorded(), seed), seed, most)
    reference, ref_stats, _ = _decode(reads, runs=False)
    for parts in (False, True):
        got, stats, blocks = _decode(reads, runs=True, parts=parts)
        assert repr(got) == repr(reference)            # (repr: a flipped byte may make a NaN, which != itself)
        assert stats == ref_stats
        if parts and most > 200:
            assert blocks > 5                          # the runs were taken
    assert ref_stats.checksum_errors > 0 and ref_stats.gaps > 0 and ref_stats.bytes_skipped > 0


def test_a_block_holds_the_rows_the_samples_stack_to():
    reads = _reads(_recorded(), 5, 3000)
    decoder = XsensDecoder(sensor_id="imu")
    offline = XsensDecoder(sensor_id="imu")
    offline.runs = False
    for data in reads:
        block = decoder.feed_parts(data, 0.0).block()
        expected = samples_to_block(offline.feed(data, 0.0))
        for name in ("t_s", "gyro_rad_s", "accel_m_s2", "mag", "flags", "counter"):
            np.testing.assert_array_equal(getattr(block, name), getattr(expected, name), err_msg=name)
        assert block.mag_unit == expected.mag_unit == ("au" if len(expected) else "")


def test_runs_flag_counter_and_clock_jumps_and_clipping_as_messages_do():
    """A run with a lost counter value, a clock that stands still, one that wraps at 2^32, a counter wrapping at
    2^16 and a clipping status word: the same flags, counters and times as message by message."""
    messages = []
    counter, ticks = 65530, (1 << 32) - 25
    for k in range(40):
        counter = (counter + (2 if k == 9 else 1)) & 0xFFFF
        ticks = (ticks + (0 if k == 20 else 10)) & 0xFFFFFFFF
        status = (1 << 8) if k == 30 else 0
        messages.append(encode_mtdata2([(XDI_PACKET_COUNTER, struct.pack(">H", counter)),
                                        (XDI_SAMPLE_TIME_FINE, struct.pack(">I", ticks)),
                                        (XDI_STATUS_WORD, struct.pack(">I", status)),
                                        (XDI_RATE_OF_TURN, struct.pack(">3f", 0.1 * k, -0.2, 0.3))]))
    data = b"".join(messages)
    for cut in (len(data), 47 * RUN_MIN + 5, 100):
        reads = [data[i:i + cut] for i in range(0, len(data), cut)]
        reference, ref_stats, _ = _decode(reads, runs=False)
        got, stats, blocks = _decode(reads, runs=True, parts=True)
        assert got == reference and stats == ref_stats and blocks >= (cut > 47 * RUN_MIN)
    assert [s.counter for s in got][:2] == [65531, 65532] and got[-1].counter == 65530 + 41
    assert sum(bool(s.flags & 1) for s in got) == 2 and sum(bool(s.flags & 2) for s in got) == 1


@pytest.mark.parametrize("n", [SMALL_RUN, SMALL_RUN + 1, 500])
def test_unwrap_many_is_update_after_update(n):
    rng = np.random.default_rng(n)
    raw = np.cumsum(rng.integers(0, 30000, n)) % 65536
    raw[n // 3] = raw[n // 3 - 1]                   # a zero step
    raw[n // 2] = (raw[n // 2 - 1] - 5) % 65536     # a backward one
    for first in (None, 65000):
        one, many = Unwrapper(65536), Unwrapper(65536)
        if first is not None:
            one.update(first), many.update(first)
        expected = [one.update(int(r)) for r in raw]
        values, steps = unwrap_many(many, raw)
        assert values.tolist() == [v for v, _ in expected]
        assert steps.tolist() == [s or 0 for _, s in expected]
        assert (many._last_raw, many._wraps) == (one._last_raw, one._wraps)


@pytest.mark.parametrize("forward, modulus", [(False, 1 << 16), (True, 1 << 32)])
def test_unwrap_run_is_update_after_update_and_says_when_every_step_is_the_usual_one(forward, modulus):
    """Reads of a counter (steps of 1) and of a clock (steady forward steps), each read unwrapped at once: the
    values and steps of one update per value; ``steps`` None exactly when every step was the usual one, including
    reads that wrap (inside the read or at its first value), stand still, jump or go back."""
    rng = np.random.default_rng(7)
    step = 1 if not forward else 10
    raw, value = [], modulus - 37 * step
    for k in range(3000):
        jump = rng.random()
        value += step if jump > 0.02 else int(rng.choice([0, 2 * step, -3 * step]))
        value += modulus // 2 + 5 if k == 2000 else 0          # a step that is no step forward
        raw.append(value % modulus)
    one, run = Unwrapper(modulus), Unwrapper(modulus)
    pos, reads = 0, 0
    while pos < len(raw):
        n = int(rng.integers(1, 12))
        chunk = np.array(raw[pos:pos + n], dtype=">u2" if modulus == 1 << 16 else ">u4")
        pos += n
        expected = [one.update(int(r)) for r in chunk]
        values, steps = unwrap_run(run, chunk, forward=forward)
        assert values.dtype == np.int64 and values.tolist() == [v for v, _ in expected]
        if steps is None:
            # a counter: every step 1; a clock: every step forward (what the decoder flags are made of)
            assert all(s == 1 for _, s in expected) if not forward else all(s for _, s in expected)
            reads += run._wraps > 0
        else:
            assert steps.tolist() == [s or 0 for _, s in expected]
        assert (run._last_raw, run._wraps) == (one._last_raw, one._wraps)
    assert reads > 100                                # the usual reads were taken, after a wrap too


def test_a_live_read_of_a_few_whole_messages_is_one_block_with_the_samples_of_the_message_path():
    """A read loop's read holds a few whole messages (8 ports read every 8 ms at 1 kHz: ~8, often fewer): each
    read of 2 or more is one block (no Sample made per message), with exactly the samples, flags and statistics
    the message-by-message path gives; a read of one message is that one sample."""
    frames = _recorded()
    size = 4 + frames[3] + 1                        # every message of the recording has one layout
    reads, pos, rng = [], 0, random.Random(3)
    while pos + 12 * size <= len(frames):
        n = rng.choice([1, 2, 3, 5, 7, 8, 9, 12])
        reads.append(frames[pos:pos + n * size])
        pos += n * size
    live, offline = XsensDecoder(sensor_id="imu"), XsensDecoder(sensor_id="imu")
    offline.runs = False
    for i, data in enumerate(reads):
        got = live.feed_parts(data, 0.008 * i)
        expected = offline.feed(data, 0.008 * i)
        assert len(got.parts) == 1 and isinstance(got.parts[0], SampleBlock) == (len(expected) > 1)
        assert repr(got.samples()) == repr(expected)
    assert live.stats == offline.stats and live.stats.samples == sum(len(r) for r in reads) // size
