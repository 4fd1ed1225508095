"""Benchmark of the live optical reference (``imurig live --reference``): the reference channel's latency and the
live error's agreement with the offline check.

    python -m imurig.cli.bench.reference [--quick]

- **Latency**, mocap frame time -> shown: the fake QTM server of the tests (``tests/mocap/qtm_server.py``, on
  loopback, replaying ``replay_logs/broad07_markers.c3d`` at 95 Hz) is read by the real client
  (:class:`~imurig.drivers.reference.qtm.QtmReference`, Qualisys' ``qtm-rt``) into the live session's reference
  (:class:`~imurig.cli.sessions.live_reference.LiveReferenceSession`) drained at 60 view frames/s, as ``imurig live``
  does. Per newest frame of each view frame: the view frame's time minus the instant the server's schedule made the
  frame due (its mocap time on the host clock, known exactly in process). Includes the wait for the next view
  frame (up to 16.7 ms), not the render.
- **Agreement**: the bundled trial's samples through the live stream's sensor stage with the live alignment (mount,
  world and clock offset online from the first seconds, refitted every 2 s), the c3d's frames handed over on the
  host clock as they would arrive; against the offline check's error (``rig.check.replay_reference``: the check's
  own clock offset and mount over the whole overlap, the world fitted over the whole recording) of the same
  orientations. RMS of the difference of the two per-sample errors, degrees, over the samples where both exist
  (the live one from its first mount on).
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from imurig.cli.bench._data import bundled_file


def _tests_dir():
    """The checkout's ``tests/`` (its fake servers), or None for an installed package."""
    tests = bundled_file("replay_logs/broad07_markers.c3d").parents[1] / "tests"
    return tests if (tests / "mocap" / "qtm_server.py").is_file() else None


def latency(seconds: float) -> dict:
    """Frame time -> view frame over ``seconds`` against the fake QTM server (ms: median, p99, frames)."""
    tests = _tests_dir()
    if tests is None:
        return {"skipped": "needs the repository's tests/mocap (the fake servers)"}
    sys.path.insert(0, str(tests))
    from mocap.qtm_server import QtmServer

    from imurig.cli.sessions.live_reference import LiveReferenceSession
    from imurig.rig.model import load_rig

    rig = load_rig(str(tests / "data" / "rigs" / "broad07_markers.toml"))
    server = QtmServer(start_delay_s=0.5).start()
    session = LiveReferenceSession(server.url, rig, say=lambda text: None)
    sched = server.schedule
    out = []
    frame = session.frames(lambda: None)
    session.start()
    try:
        t_end = time.monotonic() + seconds + 0.5
        next_frame = time.monotonic()
        while time.monotonic() < t_end:
            frame()
            f = session.stream.latest
            if f is not None and (not out or out[-1][0] != f.frame_number):
                due_s = sched.due_time_ns(f.frame_number - sched.first - 1) * 1e-9
                out.append((f.frame_number, time.monotonic() - due_s))
            next_frame += 1 / 60
            time.sleep(max(0.0, next_frame - time.monotonic()))
        status = session.source.status
    finally:
        session.stop()
        server.stop()
    ms = np.array([x for _, x in out]) * 1e3
    if not len(ms):
        return {"error": f"no frame reached the view ({status.summary()})"}
    return {"median": round(float(np.median(ms)), 2), "p99": round(float(np.percentile(ms, 99)), 2),
            "view_frames": len(ms), "frames": status.frames, "dropped": status.dropped,
            "source_latency_ms": None if math.isnan(status.latency_ms) else round(status.latency_ms, 2),
            "scope": f"fake QTM on loopback, qtm-rt client, 60 view frames/s, {seconds:g} s"}


def agreement(t0_c3d_s: float, t1_c3d_s: float) -> dict:
    """Live per-sample error against the offline check's over c3d times [t0, t1) s (deg)."""
    from imurig.drivers.reference.base import ReferenceAddress, ReferenceFrame, ReferenceSource, ReferenceStatus
    from imurig.drivers.sources import open_replay
    from imurig.rig.check.live_alignment import LiveAlignment
    from imurig.rig.check.markers import read_c3d
    from imurig.rig.check.reference_stream import BodyTrack, ReferenceStream
    from imurig.rig.check.replay_reference import replay_reference
    from imurig.rig.stream import SensorSetup, SensorStream, StreamParams, block_rate_hz

    log, c3d = bundled_file("replay_logs/broad07_xsens.mcap"), bundled_file("replay_logs/broad07_markers.c3d")
    block = next(iter(open_replay(str(log)).channels.values())).block
    data = read_c3d(c3d)
    start_device_s, host0, latency_s = 125.0, 1000.0, 0.002      # make_broad_markers.py: c3d 0 = device 125 s

    class Frames(ReferenceSource):
        def __init__(self):
            super().__init__(ReferenceAddress("qtm", "bench", 1, "qtm://bench:1"))
            self.next, self.pending = 0, []

        def start(self):
            pass

        def stop(self):
            pass

        def release(self, host_s):
            while self.next < len(data.t_s) and data.t_s[self.next] + host0 + latency_s <= host_s:
                i = self.next
                self.pending.append(ReferenceFrame(i, float(data.t_s[i]), int((data.t_s[i] + host0 + latency_s) * 1e9),
                                                   marker_names=data.names, marker_position_m=data.positions_m[i]))
                self.next += 1

        def drain(self):
            out, self.pending = self.pending, []
            return out

        @property
        def status(self):
            return ReferenceStatus(self.url, True)

        @property
        def names(self):
            return (), data.names

    params = StreamParams(estimator="vqf")
    src = Frames()
    track = BodyTrack("imu", tuple(data.names))
    stream = ReferenceStream(src, {"imu": track})
    live = LiveAlignment(track)
    sensor = SensorStream("imu", params, SensorSetup(reference=live))
    live.bind(lambda t: np.asarray(t) - start_device_s + host0, lambda: sensor.t_first_s)
    i0, i1 = np.searchsorted(block.t_s, [t0_c3d_s + start_device_s, t1_c3d_s + start_device_s])
    ts, qs, errs = [], [], []
    t_cpu = time.perf_counter()
    for a in range(i0, i1, 5):                          # ~17 ms reads, as a 286 Hz Xsens arrives
        rows_in = block.rows(slice(a, min(a + 5, i1)))
        src.release(rows_in.t_s[-1] - start_device_s + host0 + latency_s + 1e-3)
        stream.update()
        live.maybe_refit()
        rows = sensor.push(rows_in)
        ts.append(rows.t_s), qs.append(rows.q_ref_sensor), errs.append(rows.error_rad)
    cpu_s = time.perf_counter() - t_cpu
    plain = SensorStream("imu", params, SensorSetup())           # the same reads without a reference: the floor
    t_cpu = time.perf_counter()
    for a in range(i0, i1, 5):
        plain.push(block.rows(slice(a, min(a + 5, i1))))
    plain_s = time.perf_counter() - t_cpu
    t, q, e_live = np.concatenate(ts), np.concatenate(qs), np.concatenate(errs)
    rate = block_rate_hz(block, params.estimator)
    _, offline = replay_reference(str(c3d), block, params, rate)
    e_off = offline.error_rad(t - float(block.t_s[0]), q)
    both = np.isfinite(e_live) & np.isfinite(e_off)
    if not both.any():
        return {"error": "no sample with both errors"}
    d = np.degrees(e_live[both] - e_off[both])
    first = float(t[np.flatnonzero(np.isfinite(e_live))[0]] - t[0])
    return {"rms_diff_deg": round(float(np.sqrt(np.mean(d * d))), 3),
            "p95_abs_diff_deg": round(float(np.percentile(np.abs(d), 95)), 3),
            "live_rms_deg": round(float(np.degrees(np.sqrt(np.mean(e_live[both] ** 2)))), 3),
            "offline_rms_deg": round(float(np.degrees(np.sqrt(np.mean(e_off[both] ** 2)))), 3),
            "samples": int(both.sum()), "first_error_after_s": round(first, 2),
            "live_us_per_sample": round(cpu_s / max(len(t), 1) * 1e6, 1),
            "stream_only_us_per_sample": round(plain_s / max(len(t), 1) * 1e6, 1),
            "mount": live.describe(),
            "scope": f"BROAD trial 07, c3d {t0_c3d_s:g}-{t1_c3d_s:g} s, vqf, reads of 5 samples"}


def run(quick: bool = False) -> dict:
    lat = latency(2.0 if quick else 20.0)
    agree = agreement(23.0, 30.0 if quick else 58.0)
    return {"reference_live": {"latency_ms": lat, "agreement": agree}}


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    print(json.dumps(run(args.quick), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
