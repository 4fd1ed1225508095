"""Benchmark of the ribbon view: frame time at growing trail lengths, and live latency from a pty to the screen.

``view_fps``: the real view (:class:`viz.view.RibbonView`, offscreen EGL, 800×600, MSAA off) holding a trail of
N samples of 1 kHz motion; one frame = drain the ~17 samples that arrived in 1/60 s (1 kHz input), integrate
them, append them to the trail, rewrite the HUD, render and wait for the render to finish. The trail is filled
up front through the same trail code in large blocks. Peer, measured in the same run: the rebuild-per-frame
approach (one full-resolution ``pyvista.PolyData`` of all N samples rebuilt and drawn each frame, as the walking
skeleton drew it), in the same scene.

``latency_ms``: an Xsens MTData2 stream (the bundled recording's messages, re-timed to 100 Hz) written to the
master of a pty; a ``SerialSource`` reads the slave; the view loop is paced as the live window is
(``viz.run.FramePacer``: a frame when data arrive, at most 120/s). For each message the time from its
``write()`` to the end of the render of the first frame whose drain held its sample.

Run ``python -m imurig.bench.view [--quick]`` for a table.
"""
from __future__ import annotations

import json
import statistics
import sys
import threading
import time

import numpy as np

LENGTHS = (1000, 10000, 100000, 1000000)
RATE_HZ = 1000.0
FRAME_HZ = 60.0
MAX_FPS = 120.0         # latency: the live loop's frame cap (viz.run.FramePacer)
WINDOW = (800, 600)
WARMUP_S = 0.5          # latency: the first messages are not counted (the reader and the loop settle)
LATENCY_RUNS = 5        # latency: a shared machine stalls now and then; the p99 of one 4 s run is its 4th worst


def _timing(values_s: list[float], cpu_s: list[float] | None = None) -> dict:
    """Median, min, max in ms of several runs (wall clock), and the median CPU time of the process (the software
    renderer's threads included) when given: on a shared machine wall time also counts other programs."""
    ms = [v * 1e3 for v in values_s]
    out = {"median_ms": round(statistics.median(ms), 3), "min_ms": round(min(ms), 3), "max_ms": round(max(ms), 3),
           "runs": len(ms)}
    if cpu_s:
        out["cpu_median_ms"] = round(statistics.median(cpu_s) * 1e3, 3)
    return out


def motion(n: int, t0_s: float = 0.0, sensor_id: str = "bench"):
    """A smooth, never-repeating 1 kHz gyro signal: (t (n,), gyro (n, 3) rad/s)."""
    t = t0_s + np.arange(n) / RATE_HZ
    gyro = np.stack([1.3 * np.sin(0.37 * t) + 0.6 * np.sin(2.1 * t + 1.0),
                     1.1 * np.cos(0.23 * t) + 0.5 * np.sin(1.7 * t),
                     0.9 * np.sin(0.11 * t + 0.5) + 0.4 * np.cos(2.9 * t)], axis=1)
    return t, gyro


class _ListSource:
    """Hands out pre-built samples, ``per_frame`` at a time (the bench's stand-in for a port)."""

    def __init__(self, samples, per_frame: int):
        self.samples = samples
        self.per_frame = per_frame
        self.i = 0
        self.status = None

    def drain(self):
        out = self.samples[self.i:self.i + self.per_frame]
        self.i += self.per_frame
        return out


def _samples(t, gyro, sensor_id="bench"):
    from drivers.sample import Sample

    return [Sample(sensor_id, float(ti), gyro_rad_s=tuple(map(float, wi))) for ti, wi in zip(t, gyro)]


def _prefill(view, n: int, sensor_id: str = "bench") -> float:
    """Put n samples of trail into the view (through the trail code, in blocks). Returns the log time reached."""
    from rig.integrate import integrate
    from viz.ribbon import pointer_tip_path, quat_to_matrices

    t, gyro = motion(n)
    q, _ = integrate(t, gyro, method="zoh")
    # One real sample creates the body (actors, track); the rest goes straight into its trail.
    view.ingest(_samples(t[:1], gyro[:1], sensor_id))
    body = view.bodies[sensor_id]
    block = 65536
    for a in range(1, n, block):
        b = min(a + block, n)
        body.sweep.append(pointer_tip_path(q[a:b]), quat_to_matrices(q[a:b]), t[a:b])
    view._value_max = float(t[-1])
    return float(t[-1])


def frame_time_view(n: int, frames: int, lean: bool = True) -> dict:
    """Median frame time of the real view with an n-sample trail (see the module docstring); ``lean``: without
    the shaded sphere and the gradient background (``--lean``)."""
    from viz.scene import new_plotter
    from viz.view import RibbonView, ViewOptions

    per_frame = int(round(RATE_HZ / FRAME_HZ))
    plotter = new_plotter(True, WINDOW)
    view = RibbonView(plotter, _ListSource([], per_frame), ViewOptions(title="bench", lean=lean))
    t_end = _prefill(view, n)
    t_new, g_new = motion(per_frame * (frames + 3), t0_s=t_end + 1 / RATE_HZ)
    view.source.samples = _samples(t_new, g_new)
    rw = plotter.render_window
    times, cpu = [], []
    for k in range(frames + 3):
        t0, c0 = time.perf_counter(), time.process_time()
        view.step()
        rw.Render()
        rw.WaitForCompletion()
        if k >= 3:                    # the first frames upload everything
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    body = view.bodies["bench"]
    drawn = body.sweep.drawn_rings
    plotter.close()
    out = _timing(times, cpu)
    out["drawn_rings"] = drawn
    return out


def frame_time_rebuild(n: int, frames: int) -> dict:
    """Peer: rebuild the full-resolution ribbon of all n samples every frame, and draw it (same scene)."""
    import pyvista as pv

    from rig.integrate import integrate
    from viz.ribbon import frame_ribbon_vertices, pointer_tip_path, strip_faces
    from viz.scene import new_plotter
    from viz.view import RibbonView, ViewOptions

    per_frame = int(round(RATE_HZ / FRAME_HZ))
    plotter = new_plotter(True, WINDOW)
    RibbonView(plotter, _ListSource([], per_frame), ViewOptions(title="bench", lean=True))
    t, gyro = motion(n + per_frame * (frames + 3))
    q, _ = integrate(t, gyro, method="zoh")
    rw = plotter.render_window
    times, cpu = [], []
    for k in range(frames + 3):
        m = n + per_frame * (k + 1)
        t0, c0 = time.perf_counter(), time.process_time()
        verts = frame_ribbon_vertices(pointer_tip_path(q[:m]), q[:m], 0.09).astype(np.float32)
        mesh = pv.PolyData(verts, faces=strip_faces(m))
        mesh.point_data["value"] = np.repeat(t[:m], 2).astype(np.float32)
        plotter.add_mesh(mesh, scalars="value", cmap="viridis", name="rebuilt", show_scalar_bar=False,
                         render=False)
        rw.Render()
        rw.WaitForCompletion()
        if k >= 3:
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    plotter.close()
    return _timing(times, cpu)


def _bundled_messages(n: int) -> list[bytes]:
    """The first n complete Xbus messages of the bundled recording (one sample each)."""
    from drivers.capture import open_capture

    from imurig.bench._data import bundled_file

    log = bundled_file("replay_logs/broad07_xsens.mcap")
    data = b"".join(chunk for _, chunk in open_capture(log).chunks[: 4 * n + 50])
    out, i = [], data.find(b"\xfa\xff\x36")
    while len(out) < n and i >= 0:
        j = data.find(b"\xfa\xff\x36", i + 3)
        if j < 0:
            break
        out.append(data[i:j])
        i = j
    return out


def latency_ms(duration_s: float = 3.0, rate_hz: float = 100.0) -> dict:
    """Byte written to a pty -> end of the render of the frame that shows it (see the module docstring)."""
    import os
    import tty

    from drivers.serial_source import SerialSource
    from viz.scene import new_plotter
    from viz.view import RibbonView, ViewOptions

    messages = _bundled_messages(int(duration_s * rate_hz) + 10)
    master, slave = os.openpty()
    tty.setraw(slave)
    port = os.ttyname(slave)
    from viz.run import FramePacer, settle_heap

    pacer = FramePacer(max_fps=MAX_FPS)
    source = SerialSource(port, 115200, "xsens", sensor_id="pty", exclusive=False, reconnect=False,
                          tap=pacer.notify)
    source.start()
    written: list[float] = []
    stop = threading.Event()

    def feed():
        t0 = time.monotonic() + 0.3
        for k, msg in enumerate(messages):
            when = t0 + k / rate_hz
            while (now := time.monotonic()) < when:
                if stop.wait(min(when - now, 0.005)):
                    return
            written.append(time.monotonic())
            os.write(master, msg)

    plotter = new_plotter(True, WINDOW)
    view = RibbonView(plotter, source, ViewOptions(title="latency", lean=True))
    view.add_sensor("pty")
    rw = plotter.render_window
    for _ in range(3):                # compile the shaders before the first byte
        view.image()
    settle_heap()                     # as the live window loop does before its first frame
    shown: list[float] = []
    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    t_stop = time.monotonic() + duration_s + 0.6
    frames = 0
    t_first = time.monotonic()
    try:
        while time.monotonic() < t_stop:
            pacer.wait()                  # the live loop's pacing: draw when data arrive, at most MAX_FPS
            got = view.step()
            rw.Render()
            rw.WaitForCompletion()
            frames += 1
            shown.extend([time.monotonic()] * got)
    finally:
        stop.set()
        feeder.join()
        source.stop()
        plotter.close()
        os.close(master)
        os.close(slave)
    k = min(len(written), len(shown))
    skip = int(WARMUP_S * rate_hz)
    lat = (np.array(shown[skip:k]) - np.array(written[skip:k])) * 1e3
    return {"median": round(float(np.median(lat)), 3), "p99": round(float(np.percentile(lat, 99)), 3),
            "max": round(float(lat.max()), 3), "samples": int(k - skip), "written": len(written),
            "frame_hz": round(frames / (time.monotonic() - t_first), 1), "max_fps": MAX_FPS,
            "message_hz": rate_hz}


def run(quick: bool = False) -> dict:
    """Figures: ``view_fps`` per trail length, frame times of the view and of the rebuild peer, ``latency_ms``."""
    from viz.offscreen import prefer_offscreen

    prefer_offscreen()
    lengths = LENGTHS[:3] if quick else LENGTHS
    frames = 10 if quick else 40
    view_times, rebuild_times, fps, peer_fps = {}, {}, {}, {}
    for n in lengths:
        view_times[str(n)] = frame_time_view(n, frames)
        fps[str(n)] = round(1e3 / view_times[str(n)]["median_ms"], 1)
        peer_frames = max(3, frames // (1 + n // 100000))
        rebuild_times[str(n)] = frame_time_rebuild(n, peer_frames)
        peer_fps[str(n)] = round(1e3 / rebuild_times[str(n)]["median_ms"], 1)
    out = {"view_fps": fps, "rebuild_fps": peer_fps, "view_frame": view_times, "rebuild_frame": rebuild_times,
           "window": f"{WINDOW[0]}x{WINDOW[1]}", "input_hz": RATE_HZ}
    out["view_vs_rebuild"] = {k: round(fps[k] / peer_fps[k], 2) for k in fps}
    runs = [latency_ms(duration_s=1.5 if quick else 4.0) for _ in range(1 if quick else LATENCY_RUNS)]
    by_p99 = sorted(runs, key=lambda r: r["p99"])
    out["latency_ms"] = dict(by_p99[len(by_p99) // 2])          # the run with the median p99
    for key in ("median", "p99"):
        values = [r[key] for r in runs]
        out["latency_ms"][f"{key}_runs"] = {"median": round(statistics.median(values), 3), "min": min(values),
                                            "max": max(values), "runs": len(values)}
    return out


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    res = run(quick=quick)
    if "--json" in argv:
        print(json.dumps(res, indent=2))
        return
    print(f"view frame time, offscreen {res['window']}, MSAA off, {res['input_hz']:.0f} Hz input")
    print(f"{'trail':>9s} {'view fps':>9s} {'median ms':>10s} {'min':>7s} {'max':>7s} {'cpu ms':>7s} {'rings':>6s}"
          f" {'rebuild fps':>12s} {'cpu ms':>7s} {'view/rebuild':>13s}")
    for k, f in res["view_fps"].items():
        v, r = res["view_frame"][k], res["rebuild_frame"][k]
        print(f"{int(k):>9d} {f:>9.1f} {v['median_ms']:>10.2f} {v['min_ms']:>7.2f} {v['max_ms']:>7.2f} "
              f"{v['cpu_median_ms']:>7.2f} {v['drawn_rings']:>6d} {res['rebuild_fps'][k]:>12.1f} "
              f"{r['cpu_median_ms']:>7.2f} {res['view_vs_rebuild'][k]:>12.2f}x")
    lat = res["latency_ms"]
    print(f"latency pty write -> frame shown ({lat['message_hz']:.0f} Hz messages, {lat['frame_hz']:.0f} fps "
          f"loop): median {lat['median']:.2f} ms, p99 {lat['p99']:.2f} ms, max {lat['max']:.2f} ms "
          f"({lat['samples']} samples)")


if __name__ == "__main__":
    main(sys.argv[1:])
