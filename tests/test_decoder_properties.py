"""Properties every decoder must have: split-invariance, resync after garbage, no exception on random bytes.

Garbage is uniform random bytes (from a drawn seed), so that the odds of a false frame are the frame check's odds;
for the protocols without a checksum the garbage is restricted to what their framing can guarantee (documented in
each decoder's docstring), and the test says so.
"""
from __future__ import annotations

import random

import pytest
from hypothesis import given, settings, strategies as st

from _decoders_helpers import (csv_stream, decode_chunks, vectornav_stream, witmotion_ble_stream,
                               witmotion_stream, ximu3_stream)
from conftest import DATA
from imurig.drivers.protocols import PROTOCOLS, make_decoder

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True)


def _xsens_frames() -> list[bytes]:
    """The 16 real Xbus messages, cut by their length bytes."""
    data = (DATA / "xsens" / "all_packets_concatenated.bin").read_bytes()
    frames, pos = [], 0
    while pos < len(data):
        length = data[pos + 3]
        header = 4
        if length == 0xFF:
            length, header = int.from_bytes(data[pos + 4:pos + 6], "big"), 6
        frames.append(data[pos:pos + header + length + 1])
        pos += header + length + 1
    return frames


def _split_frames(protocol: str) -> list[bytes]:
    """A realistic stream of each protocol as its list of whole frames (messages, lines, WitMotion cycles)."""
    if protocol == "xsens":
        return _xsens_frames()
    if protocol == "witmotion":
        data = witmotion_stream(30)
        return [data[i:i + 44] for i in range(0, len(data), 44)]        # 4 frames a cycle
    if protocol == "witmotion-ble":
        data = witmotion_ble_stream(30)
        return [data[i:i + 20] for i in range(0, len(data), 20)]
    if protocol == "ximu3":
        return [line + b"\n" for line in ximu3_stream(20).split(b"\n")[:-1]] + \
               [line + b"\n" for line in ximu3_stream(20, binary=False).split(b"\n")[:-1]]
    if protocol == "csv":
        return [line + b"\n" for line in csv_stream(30).split(b"\n")[:-1]]
    if protocol == "vectornav":
        data = vectornav_stream(20)
        frames, pos = [], 0
        while pos < len(data):
            if data[pos] == 0xFA:
                frames.append(data[pos:pos + 124])
                pos += 124
            else:
                end = data.index(b"\n", pos) + 1
                frames.append(data[pos:end])
                pos = end
        return frames
    raise AssertionError(protocol)


FRAMES = {p: _split_frames(p) for p in PROTOCOLS}
REFERENCE = {p: decode_chunks(make_decoder(p), b"".join(FRAMES[p])) for p in PROTOCOLS}


def test_every_registered_protocol_is_covered():
    assert set(FRAMES) == set(PROTOCOLS)
    for protocol, samples in REFERENCE.items():
        assert len(samples) >= 9, protocol


@pytest.mark.parametrize("protocol", sorted(PROTOCOLS))
@SETTINGS
@given(data=st.data())
def test_any_split_gives_the_same_samples(protocol, data):
    stream = b"".join(FRAMES[protocol])
    cuts = data.draw(st.lists(st.integers(1, len(stream) - 1), max_size=40))
    assert decode_chunks(make_decoder(protocol), stream, cuts) == REFERENCE[protocol]


def _garbage(seed: int, size: int, forbid: tuple[bytes, ...] = (), first_ok=lambda b: True) -> bytes:
    rng = random.Random(seed)
    while True:
        g = rng.randbytes(size)
        if all(f not in g for f in forbid) and first_ok(g[0]):
            return g


# What each protocol's framing can guarantee for garbage put between frames (see the decoders' docstrings).
GARBAGE_RULES = {
    "xsens": {}, "witmotion": {}, "vectornav": {},
    "witmotion-ble": {"forbid": (b"\x55\x61", b"\x55\x71")},
    "ximu3": {"forbid": (b"\n",), "first_ok": lambda b: b < 0x80 and b != ord("^")},
    "csv": {"forbid": (b"\n",)},
}


@pytest.mark.parametrize("protocol", sorted(PROTOCOLS))
@SETTINGS
@given(data=st.data())
def test_garbage_between_frames_loses_nothing(protocol, data):
    frames = FRAMES[protocol]
    rule = GARBAGE_RULES[protocol]
    stream = b""
    for i, frame in enumerate(frames):
        if data.draw(st.booleans(), label=f"garbage before {i}"):
            g = _garbage(data.draw(st.integers(0, 2**32)), data.draw(st.integers(1, 40)), **rule)
            if protocol == "csv":
                g = b"#" + g.replace(b"\r", b"") + b"\r\n"   # a line that is not numbers (banner, debug print)
            stream += g
        stream += frame
    cuts = data.draw(st.lists(st.integers(1, len(stream) - 1), max_size=10))
    decoder = make_decoder(protocol)
    samples = decode_chunks(decoder, stream, cuts)
    if protocol in ("xsens", "witmotion", "vectornav"):
        # 8-bit/16-bit frame checks: every real sample is found in order; a false frame from the garbage is
        # possible at the checksum's odds only (test_false_frames_stay_within_checksum_odds bounds them).
        it = iter(samples)
        assert all(any(s == r for s in it) for r in REFERENCE[protocol])
        assert len(samples) - len(REFERENCE[protocol]) <= 1
    else:
        assert samples == REFERENCE[protocol]


@pytest.mark.parametrize("protocol", sorted(PROTOCOLS))
@SETTINGS
@given(blob=st.binary(max_size=3000), cuts=st.lists(st.integers(0, 3000), max_size=8))
def test_random_bytes_never_raise(protocol, blob, cuts):
    decoder = make_decoder(protocol)
    decode_chunks(decoder, blob, cuts)
    st_ = decoder.stats
    assert st_.bytes_in == len(blob)
    assert 0 <= st_.bytes_skipped <= len(blob)


# Expected false frames in uniform random bytes, per byte, from each protocol's frame check.
#   xsens: a 0xFA (1/256) whose 8-bit checksum passes (1/256);
#   witmotion: 0x55 (1/256), a valid type (13/256), checksum (1/256).
#   vectornav: 0xFA or '$VN'; CRC-16 (1/65536) — essentially none.
FALSE_FRAME_ODDS = {"xsens": 1 / 256 / 256, "witmotion": 13 / 256**3, "vectornav": 1 / 256 / 65536}


@pytest.mark.parametrize("protocol", sorted(FALSE_FRAME_ODDS))
def test_false_frames_stay_within_checksum_odds(protocol):
    blob = random.Random(1234).randbytes(400_000)
    decoder = make_decoder(protocol)
    decode_chunks(decoder, blob, range(0, len(blob), 4096))
    expected = FALSE_FRAME_ODDS[protocol] * len(blob)
    # generous bound (Poisson mean + 5 sigma + 3): a decoder that accepts unchecked frames exceeds it by far
    assert decoder.stats.frames <= expected + 5 * expected ** 0.5 + 3
