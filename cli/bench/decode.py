"""Decode throughput per protocol: MB/s and samples/s on realistic streams, fed in serial-sized reads.

Each stream is synthetic motion (a 400 Hz body swinging about all three axes, with gravity and a magnetic field)
encoded by the drivers' own encoders into the frames a device would send, in its usual output set. Every figure is
the median of several runs with their min and max; the protocols are measured in the same run, so ratios between
them (and to the Xsens decoder, the reference peer) are meaningful on any machine.

External decoder: where the vendor publishes a parser we did not write, the same bytes go through it too. x-io's
``ximu3`` (its Rust x-IMU3 API) decodes the x-IMU3 binary and ASCII streams: both must find every message with the
same values, and both are timed (``decode_vs_external``). No other protocol here has a vendor parser on PyPI.
"""
from __future__ import annotations

import math
import struct
import time

import numpy as np

from imurig.drivers import vectornav, witmotion, xsens, ximu3
from imurig.drivers.detect import detect_protocol
from imurig.drivers.protocols import make_decoder

RATE_HZ = 400.0
G = 9.80665


def _motion(n: int) -> dict[str, np.ndarray]:
    t = np.arange(n) / RATE_HZ
    w = np.stack([2.0 * np.sin(2 * np.pi * 0.7 * t), 1.5 * np.sin(2 * np.pi * 1.1 * t + 1), np.cos(2 * np.pi * 0.3 * t)],
                 axis=1)
    a = np.stack([0.5 * np.sin(2 * np.pi * 1.3 * t), 0.3 * np.cos(2 * np.pi * 0.9 * t), np.full(n, G)], axis=1)
    m = np.stack([0.2 + 0.05 * np.sin(t), 0.02 * np.cos(t), np.full(n, 0.4)], axis=1)
    half = 0.5 * np.sin(0.2 * t)
    q = np.stack([np.cos(half), np.sin(half) * 0.6, np.sin(half) * 0.8, np.zeros(n)], axis=1)
    return {"t": t, "gyro": w, "accel": a, "mag": m, "quat": q}


def _i16(v: float, full_scale: float) -> int:
    return int(max(-32768, min(32767, round(v / full_scale * 32768))))


def make_stream(protocol: str, n: int) -> bytes:
    """``n`` samples of ``protocol`` as wire bytes (``vectornav-ascii``/``ximu3-ascii`` for the text forms)."""
    mo = _motion(n)
    out = bytearray()
    for k in range(n):
        t, w, a, m, q = mo["t"][k], mo["gyro"][k], mo["accel"][k], mo["mag"][k], mo["quat"][k]
        if protocol == "xsens":
            out += xsens.encode_mtdata2([
                (xsens.XDI_PACKET_COUNTER, struct.pack(">H", k & 0xFFFF)),
                (xsens.XDI_SAMPLE_TIME_FINE, struct.pack(">I", int(t * 10_000))),
                (xsens.XDI_QUATERNION, struct.pack(">4f", *q)),
                (xsens.XDI_ACCELERATION, struct.pack(">3f", *a)),
                (xsens.XDI_RATE_OF_TURN, struct.pack(">3f", *w)),
                (xsens.XDI_MAGNETIC_FIELD, struct.pack(">3f", *m)),
                (xsens.XDI_STATUS_WORD, struct.pack(">I", 0)),
            ])
        elif protocol == "witmotion":
            out += witmotion.encode_words(witmotion.TYPE_ACCEL, (*(_i16(v / G, 16) for v in a), 2500))
            out += witmotion.encode_words(witmotion.TYPE_GYRO, (*(_i16(math.degrees(v), 2000) for v in w), 0))
            out += witmotion.encode_words(witmotion.TYPE_ANGLE, (100, -200, 3000, 0))
            out += witmotion.encode_words(witmotion.TYPE_MAG, (*(_i16(v, 1) for v in m / 4), 2500))
            out += witmotion.encode_words(witmotion.TYPE_QUATERNION, tuple(_i16(v, 1) for v in q))
        elif protocol == "witmotion-ble":
            out += witmotion.encode_ble_frame(tuple(_i16(v / G, 16) for v in a),
                                              tuple(_i16(math.degrees(v), 2000) for v in w), (100, -200, 3000))
        elif protocol == "vectornav":
            out += vectornav.encode_binary({
                vectornav.COMMON_TIME_STARTUP: struct.pack("<Q", int(t * 1e9)),
                vectornav.COMMON_QUATERNION: struct.pack("<4f", q[1], q[2], q[3], q[0]),
                vectornav.COMMON_ANGULAR_RATE: struct.pack("<3f", *w),
                vectornav.COMMON_ACCEL: struct.pack("<3f", *a),
                vectornav.COMMON_MAG_PRES: struct.pack("<5f", *m, 25.0, 101.3),
            })
        elif protocol == "vectornav-ascii":
            values = [10.0, -2.0, 1.0, *m, *a, *w]
            out += vectornav.ascii_message("VNYMR," + ",".join(f"{v:+09.4f}" for v in values))
        elif protocol in ("ximu3", "ximu3-ascii"):
            enc = ximu3.encode_inertial_binary if protocol == "ximu3" else ximu3.encode_inertial_ascii
            out += enc(int(t * 1e6), tuple(np.degrees(w)), tuple(a / G))
        elif protocol == "csv":
            out += ("%.4f,%.3f,%.3f,%.3f,%.4f,%.4f,%.4f\r\n" % (t, *np.degrees(w), *(a / G))).encode()
        else:
            raise ValueError(protocol)
    return bytes(out)


STREAMS = ("xsens", "witmotion", "witmotion-ble", "vectornav", "vectornav-ascii", "ximu3", "ximu3-ascii", "csv")


def _decode_time(protocol: str, data: bytes, chunk: int) -> tuple[float, int]:
    decoder = make_decoder(protocol.removesuffix("-ascii"))
    chunks = [data[i:i + chunk] for i in range(0, len(data), chunk)]
    start = time.perf_counter()
    n = 0
    for c in chunks:
        n += len(decoder.feed(c, 0.0))
    n += len(decoder.flush())
    return time.perf_counter() - start, n


def _ours(protocol: str, data: bytes) -> list:
    decoder = make_decoder(protocol.removesuffix("-ascii"))
    out = []
    for i in range(0, len(data), 256):
        out += decoder.feed(data[i:i + 256], 0.0)
    return out + decoder.flush()


def _ximu3_parse(path: str, expected: int, timeout_s: float = 60.0) -> tuple[list, float]:
    """x-io's own parser (``ximu3``, Rust, behind a Python callback per message) on a file of x-IMU3 bytes:
    ``([(timestamp µs, gyro °/s (3), accel g (3))], seconds from open to the last inertial message)``."""
    import ximu3

    got: list = []
    connection = ximu3.Connection(ximu3.FileConnectionConfig(path))
    connection.add_inertial_callback(lambda m: got.append(
        (m.timestamp, m.gyroscope_x, m.gyroscope_y, m.gyroscope_z,
         m.accelerometer_x, m.accelerometer_y, m.accelerometer_z)))
    t0 = time.perf_counter()
    connection.open()
    deadline = t0 + timeout_s
    while len(got) < expected and time.perf_counter() < deadline:
        time.sleep(0.0005)
    elapsed = time.perf_counter() - t0
    connection.close()
    return got, elapsed


def external(quick: bool) -> dict:
    """Our x-IMU3 decoder against x-io's parser on the same bytes (binary and ASCII): do both decode every message to
    the same values (times µs → s, °/s → rad/s, g → m/s²), and how fast (samples/s, median of the runs; theirs
    runs
    on its own thread from a file and calls back into Python per message, ours takes 256-byte reads in Python)."""
    import tempfile

    try:
        import ximu3  # noqa: F401
    except ImportError:
        return {"note": "ximu3 not installed (pip install ximu3): no external decoder to compare with"}
    n = 2_000 if quick else 20_000
    runs = 3 if quick else 5
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for protocol in ("ximu3", "ximu3-ascii"):
            data = make_stream(protocol, n)
            path = f"{tmp}/{protocol}.bin"
            with open(path, "wb") as f:
                f.write(data)
            theirs, ours, t_theirs, t_ours = [], [], [], []
            for _ in range(runs):
                theirs, dt = _ximu3_parse(path, n)
                t_theirs.append(dt)
                t0 = time.perf_counter()
                ours = _ours(protocol, data)
                t_ours.append(time.perf_counter() - t0)
            ref = np.array(theirs, dtype=np.float64).reshape(-1, 7)
            mine = np.array([(s.t_s, *s.gyro_rad_s, *s.accel_m_s2) for s in ours], dtype=np.float64).reshape(-1, 7)
            same = len(ref) == len(mine) == n
            if same:
                dt_s = np.abs(mine[:, 0] - ref[:, 0] * 1e-6).max()
                gyro = np.abs(mine[:, 1:4] - np.radians(ref[:, 1:4])).max()
                accel = np.abs(mine[:, 4:7] - ref[:, 4:7] * G).max()
            else:
                dt_s = gyro = accel = float("nan")
            out[protocol] = {"messages": n, "imurig_decoded": len(mine), "ximu3_decoded": len(ref),
                             "max_time_diff_s": float(dt_s), "max_gyro_diff_rad_s": float(gyro),
                             "max_accel_diff_m_s2": float(accel),
                             "agree": bool(same and dt_s < 1e-9 and gyro < 1e-6 and accel < 1e-5),
                             "imurig_samples_per_s": n / float(np.median(t_ours)),
                             "ximu3_samples_per_s": n / float(np.median(t_theirs))}
    return out


def _stats(values: list[float]) -> dict[str, float]:
    return {"median": float(np.median(values)), "min": float(min(values)), "max": float(max(values))}


def run(quick: bool = False) -> dict:
    """Decode each protocol's stream (``quick``: fewer samples and runs) in 256-byte and 4-kB reads.

    Returns ``{"samples": n, "runs": r, "protocols": {name: {"bytes", "mb_s" {median,min,max},
    "samples_s" {…}, "us_per_sample", "mb_s_4k" {…}, "detect_ms" {…}, "detected", "vs_xsens",
    "sensors_at_400hz"}}}``; ``detect_ms`` times :func:`detect_protocol` on a 4-kB block of the stream.
    """
    n = 2_000 if quick else 20_000
    runs = 3 if quick else 5
    streams = {p: make_stream(p, n) for p in STREAMS}
    out: dict = {"samples": n, "runs": runs, "rate_hz": RATE_HZ, "chunk_bytes": 256, "protocols": {}}
    for protocol, data in streams.items():
        times, times_4k = [], []
        count = 0
        for _ in range(runs):
            dt, count = _decode_time(protocol, data, 256)
            times.append(dt)
            times_4k.append(_decode_time(protocol, data, 4096)[0])
        mb = len(data) / 1e6
        out["protocols"][protocol] = {
            "bytes": len(data), "decoded": count,
            "mb_s": _stats([mb / t for t in times]),
            "samples_s": _stats([count / t for t in times]),
            "us_per_sample": float(np.median(times)) / count * 1e6,
            "mb_s_4k": _stats([mb / t for t in times_4k]),
        }
    # protocol detection on a 4-kB block, as the serial transport runs it at each candidate baud rate
    for protocol, data in streams.items():
        block = data[1000:5096]
        found = detect_protocol(block)
        times = []
        for _ in range(runs * 4):
            start = time.perf_counter()
            detect_protocol(block)
            times.append((time.perf_counter() - start) * 1e3)
        out["protocols"][protocol]["detect_ms"] = _stats(times)
        out["protocols"][protocol]["detected"] = found.protocol
    ref = out["protocols"]["xsens"]["samples_s"]["median"]
    for fig in out["protocols"].values():
        fig["vs_xsens"] = fig["samples_s"]["median"] / ref
        fig["sensors_at_400hz"] = fig["samples_s"]["median"] / RATE_HZ
    # headline figures for `imurig bench` (medians)
    out["decode_mb_per_s"] = {p: f["mb_s"]["median"] for p, f in out["protocols"].items()}
    out["decode_samples_per_s"] = {p: f["samples_s"]["median"] for p, f in out["protocols"].items()}
    out["decode_vs_external"] = external(quick)
    return out


def _table(result: dict) -> str:
    lines = [f"decode: {result['samples']} samples a stream, median (min–max) of {result['runs']} runs, "
             f"{result['chunk_bytes']}-byte reads",
             f"{'protocol':16} {'MB/s':>20} {'ksamples/s':>22} {'µs/sample':>10} {'MB/s 4k':>8} "
             f"{'vs xsens':>8} {'400 Hz IMUs':>11} {'detect ms':>9} detected"]
    for name, f in result["protocols"].items():
        mb, ks = f["mb_s"], f["samples_s"]
        lines.append(f"{name:16} {mb['median']:7.2f} ({mb['min']:.2f}–{mb['max']:.2f}) "
                     f"{ks['median'] / 1e3:8.1f} ({ks['min'] / 1e3:.1f}–{ks['max'] / 1e3:.1f}) "
                     f"{f['us_per_sample']:10.2f} {f['mb_s_4k']['median']:8.2f} {f['vs_xsens']:8.2f} "
                     f"{f['sensors_at_400hz']:11.0f} {f['detect_ms']['median']:9.2f} {f['detected']}")
    for name, f in result["decode_vs_external"].items():
        if isinstance(f, dict):
            lines.append(f"{name} against x-io's ximu3 parser: agree {f['agree']} ({f['imurig_decoded']} / "
                         f"{f['ximu3_decoded']} of {f['messages']}; max gyro diff {f['max_gyro_diff_rad_s']:.2g} "
                         f"rad/s), imurig {f['imurig_samples_per_s'] / 1e3:.0f} k samples/s, ximu3 "
                         f"{f['ximu3_samples_per_s'] / 1e3:.0f} k samples/s")
        else:
            lines.append(f"external decoder: {f}")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    print(_table(run(quick="--quick" in sys.argv)))
