"""The benchmark's streams are what it claims: every encoded sample decodes, nothing is skipped (no timing here)."""
from __future__ import annotations

import math

import pytest

from imurig.drivers.protocols import make_decoder
from imurig.cli.bench import decode as bench


@pytest.mark.parametrize("stream", bench.STREAMS)
def test_bench_streams_decode_completely(stream):
    data = bench.make_stream(stream, 50)
    decoder = make_decoder(stream.removesuffix("-ascii"))
    samples = decoder.feed(data, 0.0) + decoder.flush()
    assert len(samples) == 50 and decoder.stats.bytes_skipped == 0 and decoder.stats.checksum_errors == 0
    # the swing's first rate is (0, 1.5 sin 1, 1) rad/s, within each protocol's resolution
    assert samples[0].gyro_rad_s == pytest.approx((0.0, 1.5 * math.sin(1.0), 1.0), abs=2e-3)
