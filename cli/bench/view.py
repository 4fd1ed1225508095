"""Benchmark of the ribbon view: frame time at growing trail lengths, and live latency from a pty to the screen.

``view_fps``: the real view (:class:`imurig.viz.view.RibbonView`, offscreen EGL, 800×600, MSAA off) holding a trail of
N samples of 1 kHz motion; one frame = drain the ~17 samples that arrived in 1/60 s (1 kHz input), run them
through the rig stream (causal4, posing), append them to the trail, rewrite the HUD, render and wait for the
render to finish. The trail is filled up front through the same trail code in large blocks. Baseline (imurig's
own first view, not a peer: no other tool draws these ribbons), measured in the same run: the rebuild-per-frame
approach (one full-resolution ``pyvista.PolyData`` of all N samples rebuilt and drawn each frame, as the walking
skeleton drew it), in the same scene.

``latency_ms`` (offscreen) and ``latency_ms_window`` / ``latency_ms_window_lean`` (the real window loop, in a
child process on an X display): an Xsens MTData2 stream (the bundled recording's messages, re-timed to 100 Hz and
each stamped with its index: PacketCounter and SampleTimeFine, ``cli.bench._latency.restamp_xsens``) written to the
master of a pty by a process of its own (a device is outside the process that reads it); a ``SerialSource`` reads
the slave on a ``ReadLoop`` and records it, and the stream and view are those ``imurig live`` opens when it records,
its default (raw reads, JSON samples and the standard channels into a temporary MCAP file; bias auto; the full
scene with its 6 s trail window in a 1024×768 window, and ``--lean`` beside it); the view loop is paced as the live
window is (``viz.run.FramePacer``: a frame when data arrive, at most 120/s). Per frame, the newest sample it drew
(its index, from the device time of the view's newest pose) is paired with that sample's ``write()``: newest sample
-> the end of the first frame that shows it (``cli.bench._latency.newest_latencies_ms``). Three sets of five runs,
the two windows alternating; every run's p99 is kept and the headline is the worst run.

``replay_fps_full_body``: ``imurig replay replay_logs/full_body_xsens.mcap --rig replay_logs/full_body.toml`` (16
IMUs) in its default window (keys, slider), frames per second of the window loop, once per set.

Run ``python -m imurig.cli.bench.view [--quick]`` for a table.
"""
from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np

LENGTHS = (1000, 10000, 100000, 1000000)
RATE_HZ = 1000.0
FRAME_HZ = 60.0
MAX_FPS = 120.0         # latency: the live loop's frame cap (viz.run.FramePacer)
WINDOW = (800, 600)
WARMUP_S = 0.5          # latency: the first messages are not counted (the reader and the loop settle)
LATENCY_RUNS = 5        # latency: a shared machine stalls now and then; the p99 of one 4 s run is its 4th worst
LATENCY_SETS = 3        # latency: sets of LATENCY_RUNS runs; the headline is the worst run of all
LATENCY_GOAL_MS = 21.7  # newest sample -> frame p99, in every run
LIVE_WINDOW = (1024, 768)   # the window imurig live opens (--size's default)
DEFAULT_TRAIL_LABEL = "6 s"
FULL_BODY_LOG = "replay_logs/full_body_xsens.mcap"
FULL_BODY_RIG = "replay_logs/full_body.toml"
REPLAY_GOAL_FPS = 30.0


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
    from imurig.drivers.sample import Sample

    return [Sample(sensor_id, float(ti), gyro_rad_s=tuple(map(float, wi))) for ti, wi in zip(t, gyro)]


def _bench_view(plotter, source, title: str, lean: bool):
    """The real view of a one-sensor pointer fed by the rig stream from ``source`` (bias none, causal4 at the
    synthetic input's rate :data:`RATE_HZ`): the trail-length runs."""
    from imurig.rig.estimate.bias import BiasSpec
    from imurig.rig.model import default_rig
    from imurig.rig.stream import RigStream, SensorSetup, StreamParams
    from imurig.viz.view import RibbonView, ViewOptions

    sensor_id = "bench"
    rig = default_rig(sensor_id)
    stream = RigStream(rig, {sensor_id: source}, StreamParams(bias=BiasSpec("none")),
                       {sensor_id: SensorSetup(rate_hz=RATE_HZ)})
    return RibbonView(plotter, rig, ViewOptions(title=title, lean=lean), frames=stream.step)


def _live_view(plotter, device: "_PtyDevice", title: str, lean: bool = False):
    """The view ``imurig live`` opens on one port (its defaults: full scene, the 6 s trail window; ``lean``:
    ``--lean``), fed by the stream live builds when it records, its default
    (:func:`imurig.cli.sessions.live.live_stream`: estimator auto, bias auto, the rate learned from the first
    samples, the standard channels written into the device's recording)."""
    from imurig.cli.sessions.live import live_stream
    from imurig.rig.model import default_rig
    from imurig.rig.stream import StreamParams
    from imurig.viz.view import DEFAULT_TRAIL_S, RibbonView, ViewOptions

    sensor_id = device.source.sensor_id
    rig = default_rig(sensor_id)
    # live's default estimator (auto: VQF for a sensor with an accelerometer), as the command runs it
    _, frames, _ = live_stream(rig, {sensor_id: device.source}, StreamParams(estimator="auto"), device.writer)
    return RibbonView(plotter, rig, ViewOptions(title=title, lean=lean, trail_s=DEFAULT_TRAIL_S), frames=frames)


def _prefill(view, n: int) -> float:
    """Put n samples of trail into the view (through the trail code, in blocks). Returns the log time reached."""
    from imurig import quat
    from imurig.rig.estimate.integrate import integrate
    from imurig.viz.ribbon import pointer_tip_path

    t, gyro = motion(n)
    q, _ = integrate(t, gyro, method="zoh")
    sweep = next(iter(view.rig_scene.sweeps.values()))
    block = 65536
    for a in range(0, n, block):
        b = min(a + block, n)
        sweep.append(pointer_tip_path(q[a:b]), quat.as_matrix(q[a:b]), t[a:b])
    view._t_zero = 0.0
    view._value_max = float(t[-1])
    return float(t[-1])


def frame_time_view(n: int, frames: int, lean: bool = True) -> dict:
    """Median frame time of the real view with an n-sample trail (see the module docstring); ``lean``: without
    the shaded sphere and the gradient background (``--lean``)."""
    from imurig.viz.scene import new_plotter

    per_frame = int(round(RATE_HZ / FRAME_HZ))
    plotter = new_plotter(True, WINDOW)
    source = _ListSource([], per_frame)
    view = _bench_view(plotter, source, "bench", lean)
    t_end = _prefill(view, n)
    t_new, g_new = motion(per_frame * (frames + 3), t0_s=t_end + 1 / RATE_HZ)
    source.samples = _samples(t_new, g_new)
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
    drawn = next(iter(view.rig_scene.sweeps.values())).drawn_rings
    plotter.close()
    out = _timing(times, cpu)
    out["drawn_rings"] = drawn
    return out


def frame_time_rebuild(n: int, frames: int) -> dict:
    """Peer: rebuild the full-resolution ribbon of all n samples every frame, and draw it (same scene)."""
    import pyvista as pv

    from imurig.rig.estimate.integrate import integrate
    from imurig.viz.ribbon import frame_ribbon_vertices, pointer_tip_path, strip_faces
    from imurig.viz.scene import new_plotter

    per_frame = int(round(RATE_HZ / FRAME_HZ))
    plotter = new_plotter(True, WINDOW)
    _bench_view(plotter, _ListSource([], per_frame), "bench", True)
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
    from imurig.cli.bench._data import bundled_file
    from imurig.drivers.capture import open_capture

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


def _write_messages_process(conn, messages: list[bytes], rate_hz: float) -> None:
    """Body of the latency device's process: make a raw pty and send its slave's path on ``conn``; at ``"go"``
    write ``messages[k]`` to the master at ``0.3 + k / rate_hz`` s, noting each write's ``time.monotonic()`` (one
    clock for every process); stop early at ``"stop"``; send the write times and keep the pty open until
    ``"close"`` (the reader takes the last bytes)."""
    import os
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    conn.send(os.ttyname(slave))
    conn.recv()                                       # "go"
    t0 = time.monotonic() + 0.3
    written: list[float] = []
    for k, msg in enumerate(messages):
        when = t0 + k / rate_hz
        if conn.poll(max(0.0, when - time.monotonic())):
            break                                     # "stop"
        written.append(time.monotonic())
        os.write(master, msg)
    conn.send(written)
    while conn.recv() != "close":
        pass
    os.close(master)
    os.close(slave)


class _PtyDevice:
    """The bundled recording's Xbus messages written to a pty's master at ``rate_hz`` by a process of its own (as a
    real device is outside the process that reads it: a writer thread here would take the GIL from the reader and
    the GUI ~200 times a second), each write's ``time.monotonic()`` in :attr:`written` after :meth:`close`; the
    slave is read by a :class:`SerialSource` (``source``) on a :class:`ReadLoop`, as live reads its ports, and
    recorded into a temporary MCAP file as live records by default (:attr:`writer`: raw reads, JSON samples; the
    view's stream adds the standard channels, :func:`_live_view`)."""

    def __init__(self, duration_s: float, rate_hz: float, tap) -> None:
        import multiprocessing
        import tempfile
        from pathlib import Path

        from imurig.drivers.read_loop import ReadLoop
        from imurig.drivers.recording import RecordingWriter
        from imurig.drivers.serial_source import SerialSource

        self.rate_hz = rate_hz
        from imurig.cli.bench._latency import restamp_xsens

        self.messages = restamp_xsens(_bundled_messages(int(duration_s * rate_hz) + 10), rate_hz)
        spawn = multiprocessing.get_context("spawn")
        self._conn, child = spawn.Pipe()
        self._process = spawn.Process(target=_write_messages_process, args=(child, self.messages, rate_hz),
                                      daemon=True)
        self._process.start()
        deadline = time.monotonic() + 60.0
        while not self._conn.poll(0.1):
            if not self._process.is_alive() or time.monotonic() > deadline:
                self._process.kill()
                raise RuntimeError(f"the latency bench's device process (exit {self._process.exitcode}) made no pty "
                                   "within 60 s")
        port = self._conn.recv()
        self.read_loop = ReadLoop()
        self._folder = tempfile.TemporaryDirectory(prefix="imurig-latency-")
        self.writer = RecordingWriter(Path(self._folder.name) / "latency.mcap", metadata={"protocol": "xsens"})
        self.source = SerialSource(port, 115200, "xsens", sensor_id="pty", exclusive=False, reconnect=False,
                                   recorder=self.writer, tap=tap, read_loop=self.read_loop)
        self.written: list[float] = []

    def start(self) -> None:
        self._conn.send("go")

    def close(self) -> None:
        """Stop writing, take the write times, stop the reader (it has read the last bytes), let the pty go."""
        try:
            self._conn.send("stop")
            got = self._conn.poll(10.0)
            if got:
                self.written = self._conn.recv()
            self.source.stop()
            self.read_loop.close()
            if got:
                self._conn.send("close")
        finally:
            self._process.join(timeout=10.0)
            if self._process.is_alive():
                self._process.kill()
            self._conn.close()
            self.writer.close()
            self._folder.cleanup()
        if not got:
            raise RuntimeError(f"the latency bench's device process (exit {self._process.exitcode}) sent no write "
                               "times within 10 s")


def _newest_index(view, got: int, rate_hz: float) -> int | None:
    """The restamped index of the newest sample the view's last frame drew (None when it drew none)."""
    from imurig.cli.bench._latency import sample_index

    frame = view.last_frame
    if not got or frame is None or not len(frame):
        return None
    return sample_index(float(frame.t_s[-1]), rate_hz)


def _run_figures(device: "_PtyDevice", frames: list, n_frames: int, seconds: float, rate_hz: float, window: str,
                 lean: bool) -> dict:
    from imurig.cli.bench._latency import newest_latencies_ms, run_figures

    lat, counts = newest_latencies_ms(device.written, frames, skip=int(WARMUP_S * rate_hz))
    out = run_figures(lat)
    out.update({"written": len(device.written), "frame_hz": round(n_frames / seconds, 1), "max_fps": MAX_FPS,
                "message_hz": rate_hz, "window": window, "scene": "lean" if lean else "full", **counts})
    return out


def latency_ms(duration_s: float = 3.0, rate_hz: float = 100.0, lean: bool = False,
               size: tuple[int, int] = LIVE_WINDOW) -> dict:
    """Byte written to a pty -> end of the render of the frame that shows it as its newest sample, offscreen (module
    docstring); the view as live opens it (``lean``: ``--lean``)."""
    from imurig.viz.run import FramePacer, settle_heap
    from imurig.viz.scene import new_plotter

    pacer = FramePacer(max_fps=MAX_FPS)
    device = _PtyDevice(duration_s, rate_hz, pacer.notify)
    device.source.start()
    plotter = new_plotter(True, size)
    view = _live_view(plotter, device, "latency", lean)
    rw = plotter.render_window
    for _ in range(3):                # compile the shaders before the first byte
        view.image()
    settle_heap()                     # as the live window loop does before its first frame
    frames: list[tuple[float, int | None]] = []
    device.start()
    t_stop = time.monotonic() + duration_s + 0.6
    t_first = time.monotonic()
    try:
        while time.monotonic() < t_stop:
            pacer.wait()                  # the live loop's pacing: draw when data arrive, at most MAX_FPS
            got = view.step()
            rw.Render()
            rw.WaitForCompletion()
            frames.append((time.monotonic(), _newest_index(view, got, rate_hz)))
    finally:
        device.close()
        plotter.close()
    return _run_figures(device, frames, len(frames), time.monotonic() - t_first, rate_hz,
                        f"{size[0]}x{size[1]} offscreen", lean)


def latency_ms_window(duration_s: float = 3.0, rate_hz: float = 100.0, multi_samples: int | None = None,
                      lean: bool = False, size: tuple[int, int] = LIVE_WINDOW) -> dict:
    """The same in the real window: :func:`imurig.viz.run.run_window` (``show(interactive_update=True)``, then per
    frame the pacer, ``view.step()`` and ``plotter.update()``: events, render, buffer swap), a frame counted as
    shown at the render window's ``EndEvent`` after it (the swap is done by then), with the newest sample its step
    drew. Needs an X display. ``multi_samples``: set the window's MSAA (None: the window's own default)."""
    from imurig.viz.run import FramePacer, run_window
    from imurig.viz.scene import new_plotter

    pacer = FramePacer(max_fps=MAX_FPS)
    device = _PtyDevice(duration_s, rate_hz, pacer.notify)
    device.source.start()
    plotter = new_plotter(False, size, "imurig bench: latency")
    if multi_samples is not None:
        plotter.ren_win.SetMultiSamples(multi_samples)
    msaa = int(plotter.ren_win.GetMultiSamples())
    view = _live_view(plotter, device, "latency", lean)
    stepped: list = []                # the newest index of the step since the last render (one entry, or none)
    frames: list[tuple[float, int | None]] = []
    step = view.step

    def counted_step() -> int:        # run_window calls view.step(): note what each frame draws
        got = step()
        stepped[:] = [_newest_index(view, got, rate_hz)]
        return got

    def on_render_end(*_) -> None:    # after the swap: what was drawn is on screen
        if stepped:
            frames.append((time.monotonic(), stepped[0]))
            stepped.clear()

    view.step = counted_step
    plotter.render_window.AddObserver("EndEvent", on_render_end)
    t_first = time.monotonic()
    device.start()
    try:
        n_frames = run_window(view, seconds=duration_s + 0.6 + 0.3, pacer=pacer)
    finally:
        device.close()
    out = _run_figures(device, frames, n_frames, time.monotonic() - t_first, rate_hz, f"{size[0]}x{size[1]}", lean)
    out["multi_samples"] = msaa
    return out


def replay_fps_window(seconds: float, log: str = FULL_BODY_LOG, rig: str = FULL_BODY_RIG,
                      size: tuple[int, int] = LIVE_WINDOW) -> dict:
    """Frames per second of ``imurig replay LOG --rig RIG`` in its default window (the view, keys and slider that
    command opens, the clock running from 0) over ``seconds`` of the window loop. Needs an X display."""
    from imurig.cli import build_parser
    from imurig.cli.bench._data import bundled_file
    from imurig.cli.sessions.replay import replay_stream
    from imurig.cli.sessions.view_options import view_options
    from imurig.drivers.replay import ReplayClock
    from imurig.viz.run import bind_replay_keys, run_window
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView

    args = build_parser().parse_args(["replay", str(bundled_file(log)), "--rig", str(bundled_file(rig))])
    stream = replay_stream(args, ReplayClock(args.speed, paused=True))
    options = view_options(args, False, "imurig bench: replay")
    plotter = new_plotter(False, size, options.title, multi_samples=args.msaa)
    view = RibbonView(plotter, stream.rig, options, frames=stream.step, playback=stream)
    bind_replay_keys(view, stream)
    stream.clock.seek(0.0)
    stream.clock.resume()
    t0 = time.monotonic()
    frames = run_window(view, seconds=seconds)
    wall = time.monotonic() - t0
    return {"fps": round(frames / wall, 1), "frames": frames, "seconds": round(wall, 2),
            "sensors": len(stream.rig.sensors), "window": f"{size[0]}x{size[1]}", "log": log}


def run(quick: bool = False) -> dict:
    """Figures: ``view_fps`` per trail length, frame times of the view and of the rebuild peer, the latency sets."""
    from imurig.cli.bench._latency import sets_summary
    from imurig.viz.offscreen import prefer_offscreen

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
    seconds, n_runs, n_sets = (1.5, 1, 1) if quick else (4.0, LATENCY_RUNS, LATENCY_SETS)
    out["latency_ms"] = sets_summary([[latency_ms(duration_s=seconds) for _ in range(n_runs)]], LATENCY_GOAL_MS)
    out["latency_scope"] = (f"one 100 Hz Xsens stream (each message stamped with its index), pty write -> the end of "
                            f"the first frame that shows it as its newest sample; the window as `imurig live` opens "
                            f"it (full scene, {DEFAULT_TRAIL_LABEL} trail window, {LIVE_WINDOW[0]}x{LIVE_WINDOW[1]}, "
                            f"MSAA off) and --lean beside it; offscreen: render ended (WaitForCompletion); window: "
                            f"the window's EndEvent after update() (events, render, swap) in run_window; sets of "
                            f"{n_runs} runs of {seconds:g} s, headline the worst run")
    out.update(window_latency(seconds, n_runs, n_sets, replay_s=3.0 if quick else 8.0))
    return out


def window_latency(seconds: float, runs: int, sets: int, replay_s: float = 8.0) -> dict:
    """``latency_ms_window`` (the window as ``imurig live`` opens it: full scene, trail window, 1024×768, MSAA
    off) and ``latency_ms_window_lean`` (the same with ``--lean``), ``sets`` sets of ``runs`` runs each, a child
    process per set on a real X display, the two alternating (the first of a set goes second in the next); and
    ``replay_fps_full_body`` (the bundled 16-IMU replay in its default window), once a set."""
    from imurig.cli.bench._latency import sets_summary
    from imurig.cli.bench._window import NoWindow, display, run_child

    variants = {"latency_ms_window": [], "latency_ms_window_lean": ["--lean"]}
    got: dict[str, list] = {k: [] for k in variants}
    replays = []
    try:
        with display() as name:
            for s in range(sets):
                order = list(variants) if s % 2 == 0 else list(variants)[::-1]
                for key in order:
                    got[key].append(run_child("imurig.cli.bench.view",
                                              ["--window-latency", str(runs), str(seconds), *variants[key]], name))
                replays.append(run_child("imurig.cli.bench.view", ["--replay-fps", str(replay_s)], name))
    except NoWindow as exc:
        return {"latency_ms_window": None, "latency_ms_window_note": str(exc)}
    out = {key: sets_summary(got[key], LATENCY_GOAL_MS) for key in variants}
    out["replay_fps_full_body"] = {"each_run": [r["fps"] for r in replays], "worst": min(r["fps"] for r in replays),
                                   "sensors": replays[0]["sensors"], "window": replays[0]["window"],
                                   "goal_fps": REPLAY_GOAL_FPS,
                                   "passes": min(r["fps"] for r in replays) >= REPLAY_GOAL_FPS,
                                   "scope": f"imurig replay {FULL_BODY_LOG} --rig {FULL_BODY_RIG}, default window, "
                                            f"{replay_s:g} s of the window loop per run"}
    return out


def main(argv: list[str]) -> None:
    if argv[:1] == ["--window-latency"]:           # a child of window_latency(), on a real display
        msaa = int(argv[argv.index("--msaa") + 1]) if "--msaa" in argv else None
        runs = [latency_ms_window(float(argv[2]), multi_samples=msaa, lean="--lean" in argv)
                for _ in range(int(argv[1]))]
        print(json.dumps(runs))
        return
    if argv[:1] == ["--replay-fps"]:               # a child of window_latency(), on a real display
        print(json.dumps(replay_fps_window(float(argv[1]))))
        return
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
    print(res["latency_scope"])
    for key in ("latency_ms", "latency_ms_window", "latency_ms_window_lean"):
        w = res.get(key)
        if w and w.get("runs"):
            worst = w["worst"]
            print(f"{key} ({worst['window']}, {worst['scene']} scene): worst run p99 {worst['p99']} ms, median "
                  f"{worst['median']} ms; p99 each run {w['p99_each_run']}; fps each run {w['frame_hz_each_run']};"
                  f" goal p99 < {w['goal_ms']} ms in every run: {'yes' if w['passes'] else 'no'}")
        elif key in res:
            print(f"{key}: {res.get('latency_ms_window_note')}")
    rep = res.get("replay_fps_full_body")
    if rep:
        print(f"replay_fps_full_body ({rep['sensors']} IMUs, {rep['window']}): fps each run {rep['each_run']}, "
              f"worst {rep['worst']} (goal >= {rep['goal_fps']}: {'yes' if rep['passes'] else 'no'})")


if __name__ == "__main__":
    main(sys.argv[1:])
