"""Arduino-style CSV lines: user-given columns and units, banners, half lines, line ends, the CLI options."""
from __future__ import annotations

import math

import numpy as np
import pytest

from _decoders_helpers import FUSION_CSV, decode_chunks, fusion_rows
from imurig.drivers.csvline import CsvLineDecoder
from imurig.drivers.protocols import make_decoder
from imurig.drivers.sample import FLAG_GAP_BEFORE, FLAG_HOST_TIME
from imurig.errors import InputError

G = 9.80665


def test_mpu6050_raw_counts_with_boot_noise():
    half = b"4,-131,262\r\n"                                        # the tail of a line cut by the port opening
    banner = b"Initializing I2C devices...\r\nMPU6050 connection failed\r\n"
    header = b"ax\tay\taz\tgx\tgy\tgz\r\n"
    lines = b"16384\t0\t0\t131\t-262\t0\r\n\r\n0\t-16384\t0\t0\t0\t13100\n"
    dec = make_decoder("csv", columns="ax,ay,az,gx,gy,gz", gyro_unit="raw131", accel_unit="raw16384")
    samples = decode_chunks(dec, half + banner + header + lines, cuts=range(0, 200, 5), rx_time_s=7.0)
    assert len(samples) == 2
    assert dec.stats.bytes_skipped == len(half) + len(banner) + len(header) + 2   # + the blank line's "\r\n"
    s0, s1 = samples
    assert s0.gyro_rad_s == pytest.approx((math.radians(1.0), math.radians(-2.0), 0.0))
    assert s1.gyro_rad_s == pytest.approx((0.0, 0.0, math.radians(100.0)))
    assert s0.accel_m_s2 == pytest.approx((G, 0.0, 0.0))
    assert s1.accel_m_s2 == pytest.approx((0.0, -G, 0.0))
    assert s0.t_s == 7.0 and s0.flags & FLAG_HOST_TIME


def test_fusion_csv_with_time_and_skipped_columns():
    dec = CsvLineDecoder(columns="t,gx,gy,gz,ax,ay,az,_,_,_")
    samples = decode_chunks(dec, FUSION_CSV.read_bytes(), cuts=range(0, 1_500_000, 8191))
    rows = fusion_rows()
    assert len(samples) == len(rows)
    np.testing.assert_allclose([s.t_s for s in samples], rows[:, 0])
    np.testing.assert_allclose(np.degrees([s.gyro_rad_s for s in samples]), rows[:, 1:4], rtol=1e-12)
    np.testing.assert_allclose(np.array([s.accel_m_s2 for s in samples]) / G, rows[:, 4:7], rtol=1e-12)
    assert dec.stats.bytes_skipped == len(FUSION_CSV.read_bytes().split(b"\n")[0]) + 1   # the header line
    dt = np.diff(rows[:, 0])
    assert dec.stats.gaps == int(np.sum(dt > 1.5 * np.median(dt))) == 10


def test_micros_wrap_is_unwrapped_and_gaps_flagged():
    start = 2**32 - 20_000
    stamps = [(start + 10_000 * k) % 2**32 for k in range(6)]
    stamps[5] = (start + 10_000 * 6) % 2**32                          # one sample lost after the wrap
    text = b"".join(f"{t},0.5,0,0\n".encode() for t in stamps)
    samples = decode_chunks(CsvLineDecoder(columns="t,gx,gy,gz", time_unit="us", gyro_unit="rad_s"), text)
    t = np.array([s.t_s for s in samples])
    np.testing.assert_allclose(np.diff(t), [0.01, 0.01, 0.01, 0.01, 0.02])
    assert [bool(s.flags & FLAG_GAP_BEFORE) for s in samples] == [False] * 5 + [True]
    assert samples[0].gyro_rad_s == (0.5, 0.0, 0.0) and samples[0].accel_m_s2 is None


def test_last_line_without_line_end_is_kept_and_non_finite_lines_are_skipped():
    dec = CsvLineDecoder(columns="gx,gy,gz")
    samples = decode_chunks(dec, b"1,2,3\r\nnan,1,2\r\n1,2,inf\n4;5;6")
    assert [s.gyro_rad_s for s in samples] == [tuple(math.radians(v) for v in (1, 2, 3)),
                                               tuple(math.radians(v) for v in (4, 5, 6))]
    assert dec.stats.frames == 2


@pytest.mark.parametrize("options, message", [
    ({"columns": "t,ax,ay,az"}, "needs gx,gy,gz"),
    ({"columns": "gx,gy,gz,ax,ay"}, "not all of ax,ay,az"),
    ({"columns": "gx,gy,gz,temp"}, "unknown column(s) temp"),
    ({"columns": "gx,gy,gz,gx"}, "given twice"),
    ({"gyro_unit": "deg"}, "gyro_unit 'deg'"),
    ({"time_unit": "min"}, "time_unit 'min'"),
])
def test_option_mistakes_name_the_option(options, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")) as info:
        make_decoder("csv", **options)
    assert info.value.param == next(iter(options))          # the command line puts its flag for it in front


def test_decode_cli_passes_csv_options(tmp_path, cli):
    out = tmp_path / "samples.csv"
    proc = cli("decode", str(FUSION_CSV), "--protocol", "csv", "--columns", "t,gx,gy,gz,ax,ay,az,mx,my,mz",
               "-o", str(out))
    assert "13514 gyro samples written (csv)" in proc.stderr
    header, first = out.read_text().splitlines()[:2]
    assert header.startswith("t,gx,gy,gz,ax,ay,az")
    assert float(first.split(",")[1]) == pytest.approx(math.radians(0.01644619))
    bad = cli("decode", str(FUSION_CSV), "--protocol", "xsens", "--time-unit", "ms", check=False)
    assert bad.returncode == 1 and "error: --time-unit: time_unit: not an option of protocol 'xsens'" in bad.stderr
    bad = cli("decode", str(FUSION_CSV), "--protocol", "csv", "--columns", "t,gx,gy,temp", check=False)
    assert bad.returncode == 1 and "error: --columns: columns 't,gx,gy,temp': unknown column(s) temp" in bad.stderr
    assert "Traceback" not in bad.stderr
