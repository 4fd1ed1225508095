"""The whole live pipeline's capacity: N simulated 1 kHz sensors through ptys, decoded, recorded, estimated, posed
as a rig and drawn in the real window loop, as ``imurig live`` runs them.

Per load (N sensors) one run in a child process with a real X window (the user's display or an Xvfb,
``cli/bench/_window.py``):

- a separate feeder process plays N Xsens MTi's at 1 kHz (MTData2: counter, SampleTimeFine, rate of turn,
  acceleration: 47-byte frames, BROAD trial 07's motion), one pty each, written every 1 ms;
- :class:`~imurig.drivers.serial_source.SerialSource` per pty at 921600 baud (a pty does not pace bytes, so the line
  rate is virtual; 921600 baud carries 92 kB/s, twice a 1 kHz stream's 47 kB/s), every source recording into one
  MCAP file (raw reads and a JSON copy of every sample);
- the stream as ``imurig live`` builds it when it records (its default; :func:`imurig.cli.sessions.live.live_stream`):
  a :class:`~imurig.rig.stream.RigStream` (gyro estimator, causal4, online bias: the live defaults) over a rig of N
  pointers, each device clock on the host clock, writing the standard channels of what it poses into the same file
  (``/imu/<sensor>`` per sample, ``/tf`` per pose: :class:`~imurig.rig.channels.writer.StreamRecorder`);
- :class:`~imurig.viz.view.RibbonView` in a real window driven by :func:`imurig.viz.run.run_window`, paced by a
  :class:`~imurig.viz.run.FramePacer` capped at 60 frames/s (a frame as soon as data arrive, at most 60 a second).

A load passes when nothing is lost (every frame sent reaches the stream, device counters consecutive, no queue
overflow, no checksum error, no pty overrun) and the view does not stall: at least 30 frames/s median (half the cap)
and no frame interval over 100 ms after the first second. The view is ``--lean`` (:data:`VIEW_ARGS`; MSAA is off);
the window as ``imurig live`` opens it by default is measured with one sensor beside. Figures per load: frames/s,
frame interval p99 and max, CPU per sample
of the whole process, the newest drained sample's age when its frame is on screen (device due time → the window's
``EndEvent``, after the buffer swap), and the time split by stage (GUI thread: stream, draw, render and events;
reader threads; the rest of the process: the software renderer's threads, the recorder's flush timer). One more
run at :data:`PROFILE_SENSORS` times the readers' decode and record calls one by one (``profile``).

Run ``python -m imurig.cli.bench.pipeline [--quick]`` for a table; ``--child N SECONDS [--profile] [--lean]
[--msaa K] [--screenshot PNG]`` is one run (it needs a display).
"""
from __future__ import annotations

import json
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from imurig.cli.bench._data import bundled_file

RATE_HZ = 1000.0
BAUD = 921600
FRAME_BYTES = 47                 # what SimulatedXsens sends a sample
MAX_FPS = 60.0
MIN_FPS = 30.0                   # no stall: median frames/s at least this (half the cap) ...
MAX_FRAME_INTERVAL_S = 0.1       # ... and no frame interval longer than this (after the first second)
SETTLE_S = 1.0
DRAIN_TIMEOUT_S = 5.0            # what has not arrived this long after the feeder stopped is lost
WINDOW = (1024, 768)             # the live command's default size
LOADS = (1, 2, 4, 8, 12, 16)
PROFILE_SENSORS = 8
MODULE = "imurig.cli.bench.pipeline"      # this module, as its window children run it (python -m)
MOTION_LOG = str(bundled_file("replay_logs/broad07_xsens.mcap"))
#: the view of the capacity runs: `imurig live --lean` (no shaded sphere or gradient, unlit trails; MSAA off as in
#: every imurig window). The full scene as live opens it by default is measured once beside, with one sensor
#: (``pipeline_default_view_1_sensor``).
VIEW_ARGS = ["--lean"]


class _Counted:
    """A source as the stream sees it, counting what it hands out: samples, counter breaks (the device counter wraps
    at 2^16), and the due time of the newest one (frame k of the feeder is due at ``t0 + (k + 1) / rate``)."""

    def __init__(self, source) -> None:
        self.source = source
        self.received = 0
        self.breaks = 0
        self.newest_count = -1        # samples since the start, from the wrapping counter
        self._last = None
        self.cpu_s = 0.0              # the bench's own counting, taken out of the stream's time

    def __getattr__(self, name):      # status, clock_map, ... of the real source
        return getattr(self.source, name)

    def drain(self):
        batch = self.source.drain()
        c0 = time.thread_time()
        if batch:
            self._count(np.fromiter((s.counter for s in batch), dtype=np.int64, count=len(batch)))
        self.cpu_s += time.thread_time() - c0
        return batch

    def drain_block(self):            # what the stream drains a serial source by
        block = self.source.drain_block()
        c0 = time.thread_time()
        if len(block):
            self._count(block.counter)
        self.cpu_s += time.thread_time() - c0
        return block

    def _count(self, counters: np.ndarray) -> None:
        steps = np.diff(counters, prepend=counters[0] - 1 if self._last is None else self._last) % 65536
        self.breaks += int(np.count_nonzero(steps != 1))
        self.newest_count += int(steps.sum())
        self._last = int(counters[-1])
        self.received += len(counters)


class _Stage:
    """Wraps a callable, summing its wall time and this thread's CPU time."""

    def __init__(self, fn) -> None:
        self.fn = fn
        self.wall_s = 0.0
        self.cpu_s = 0.0
        self.calls = 0

    def __call__(self, *args, **kwargs):
        w0, c0 = time.perf_counter(), time.thread_time()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.wall_s += time.perf_counter() - w0
            self.cpu_s += time.thread_time() - c0
            self.calls += 1


class _TimedRecorder:
    """The recorder as the sources see it, its writes timed on the calling (reader) threads (the profile run)."""

    def __init__(self, writer) -> None:
        self.writer = writer
        self.write_raw = _Stage(writer.write_raw)
        self.write_decoded_samples = _Stage(writer.write_decoded_samples)

    def __getattr__(self, name):
        return getattr(self.writer, name)

    @property
    def cpu_s(self) -> float:
        return self.write_raw.cpu_s + self.write_decoded_samples.cpu_s


def one_load(n_sensors: int, seconds: float, profile: bool = False, lean: bool = False,
             multi_samples: int | None = None, screenshot: str | None = None) -> dict:
    """One run of the whole pipeline with ``n_sensors`` (module docstring); needs a display (a real window).
    ``screenshot``: save the window's last frame there (PNG), to see what the run drew."""
    from imurig.cli.sessions.live import live_stream
    from imurig.drivers.pty_feeder import feed_sensors_process
    from imurig.drivers.read_loop import ReadLoop
    from imurig.drivers.recording import RecordingWriter
    from imurig.drivers.serial_source import SerialSource
    from imurig.rig.model import default_rig, pointers_rig
    from imurig.rig.stream import StreamParams
    from imurig.viz.run import FramePacer, run_window
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView, ViewOptions

    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe()
    feeder = ctx.Process(target=feed_sensors_process,
                         args=(child, n_sensors, RATE_HZ, seconds, 0.001, MOTION_LOG), daemon=True)
    feeder.start()
    tmp = tempfile.TemporaryDirectory()
    writer = RecordingWriter(Path(tmp.name) / "pipeline.mcap", metadata={"protocol": "xsens"})
    recorder = _TimedRecorder(writer) if profile else writer
    sources: dict = {}
    read_loop = ReadLoop()
    try:
        if not parent.poll(60):
            raise RuntimeError("feeder process did not start")
        paths = parent.recv()
        pacer = FramePacer(max_fps=MAX_FPS)
        sources = {f"s{i}": SerialSource(p, BAUD, "xsens", sensor_id=f"s{i}", recorder=recorder, tap=pacer.notify,
                                           read_loop=read_loop, record_samples=False)     # as live builds them
                   for i, p in enumerate(paths)}
        counted = {s: _Counted(src) for s, src in sources.items()}
        rig = default_rig("s0") if n_sensors == 1 else pointers_rig(list(sources))
        # live's defaults (estimator auto: VQF, these sensors have accelerometers), with the standard channels
        _, frames_of, _ = live_stream(rig, counted, StreamParams(estimator="auto"), writer)
        stream_stage = _Stage(frames_of)
        plotter = new_plotter(False, WINDOW, f"imurig bench: {n_sensors} sensors")
        if multi_samples is not None:
            plotter.ren_win.SetMultiSamples(multi_samples)
        view = RibbonView(plotter, rig, ViewOptions(title=f"bench {n_sensors} × 1 kHz", lean=lean),
                          frames=stream_stage)
        draw_stage = _Stage(view.step)
        view.step = draw_stage                     # run_window calls view.step(): the instance's, timed
        render_stage = _Stage(plotter.update)
        plotter.update = render_stage              # and plotter.update(): events + render + swap, timed
        lead = counted["s0"]
        frame_end, ages = [], []
        state = {"t0": None, "counts": None, "done_at": None}

        def on_render_end(*_):                     # after the buffer swap: this frame is on screen
            now = time.monotonic()
            frame_end.append(now)
            if state["t0"] is not None and lead.newest_count >= 0:
                ages.append(now - (state["t0"] + (lead.newest_count + 1) / RATE_HZ))

        plotter.render_window.AddObserver("EndEvent", on_render_end)
        for src in sources.values():
            src.start()
        decode_stages = {}
        if profile:
            for s, src in sources.items():
                decode_stages[s] = _Stage(src.decoder.feed_parts)
                src.decoder.feed_parts = decode_stages[s]

        def stop() -> bool:
            if state["counts"] is None and parent.poll():
                state["counts"] = parent.recv()
                state["done_at"] = time.monotonic()
            if state["counts"] is None:
                return False
            done = (sum(c.received for c in counted.values()) >= sum(state["counts"]["sent"])
                    or time.monotonic() - state["done_at"] > DRAIN_TIMEOUT_S)
            if done and screenshot:
                plotter.screenshot(screenshot)
            return done

        cpu0, main0 = time.process_time(), time.thread_time()
        state["t0"] = time.monotonic() + 0.5       # the window opens meanwhile
        parent.send(("go", state["t0"]))
        frames = run_window(view, seconds=seconds + 30.0, pacer=pacer, stop=stop)
        cpu = time.process_time() - cpu0
        main_cpu = time.thread_time() - main0
        for src in sources.values():
            src.stop()
        counts = state["counts"] or {"sent": [0] * n_sensors, "overrun_bytes": [0], "feeder_cpu_s": 0.0,
                                     "seconds": seconds}
        parent.send("close")
        feeder.join(10)
    finally:
        for src in sources.values():
            if src.running:
                src.stop()
        read_loop.close()
        writer.close()
        if feeder.is_alive():
            feeder.kill()
    statuses = [src.status for src in sources.values()]
    sent = sum(counts["sent"])
    received = sum(c.received for c in counted.values())
    wall = counts["seconds"]
    t_from = state["t0"] + SETTLE_S
    ends = np.array([t for t in frame_end if t_from <= t <= state["t0"] + wall])
    intervals = np.diff(ends) if len(ends) > 1 else np.array([np.nan])
    fps = 1.0 / float(np.median(intervals)) if len(ends) > 1 else 0.0
    lost = sent - received
    drops = sum(s.queue_dropped for s in statuses)
    checksum = sum(s.checksum_errors for s in statuses)
    overrun = sum(counts["overrun_bytes"])
    breaks = sum(c.breaks for c in counted.values())
    no_loss = lost == 0 and drops == 0 and checksum == 0 and overrun == 0 and breaks == 0
    stall_free = fps >= MIN_FPS and float(np.nanmax(intervals)) <= MAX_FRAME_INTERVAL_S
    readers = sum(src.thread_cpu_s for src in sources.values()) + read_loop.thread_cpu_s
    counting = sum(c.cpu_s for c in counted.values())
    stream_s = stream_stage.cpu_s - counting
    draw_s = draw_stage.cpu_s - stream_stage.cpu_s
    render_s = render_stage.cpu_s
    per = 1e6 / max(received, 1)                  # s of CPU -> µs per sample
    stages = {"reader_threads": readers * per, "stream (bias, estimator, posing, standard channels)": stream_s * per,
              "draw (trail, bodies, HUD)": draw_s * per, "render + events (GUI thread)": render_s * per,
              "GUI thread other (loop, pacing, bench counting)": (main_cpu - stream_s - draw_s - render_s) * per,
              "other threads (software renderer, recorder timer)": (cpu - main_cpu - readers) * per}
    if profile:
        decode = sum(st.cpu_s for st in decode_stages.values())
        stages["reader: decode"] = decode * per
        stages["reader: record (raw + JSON sample)"] = recorder.cpu_s * per
        stages["reader: read, queue, clock map"] = (readers - decode - recorder.cpu_s) * per
    return {
        "sensors": n_sensors, "seconds": round(wall, 2), "sent": sent, "received": received, "lost": lost,
        "counter_breaks": breaks, "queue_dropped": drops, "checksum_errors": checksum, "overrun_bytes": overrun,
        "no_loss": no_loss, "stall_free": stall_free, "ok": no_loss and stall_free,
        "frames": frames, "fps_median": round(fps, 1),
        "frame_interval_ms": {"p99": round(float(np.nanpercentile(intervals, 99)) * 1e3, 2),
                              "max": round(float(np.nanmax(intervals)) * 1e3, 2)},
        "newest_sample_to_frame_ms": _summary_ms(ages[int(len(ages) * 0.1):]),
        "cpu_us_per_sample": round(cpu * per, 2),
        "process_cpu_pct": round(100 * cpu / wall, 1),
        "process_cpu_pct_per_sensor": round(100 * cpu / wall / n_sensors, 1),
        "feeder_cpu_pct": round(100 * counts["feeder_cpu_s"] / wall, 1),
        "stage_cpu_us_per_sample": {k: round(v, 2) for k, v in stages.items()},
        "stage_wall_ms_per_frame": {"stream": round(1e3 * (stream_stage.wall_s) / max(frames, 1), 3),
                                    "draw": round(1e3 * (draw_stage.wall_s - stream_stage.wall_s) / max(frames, 1), 3),
                                    "render + events": round(1e3 * render_stage.wall_s / max(frames, 1), 3)},
        "recording_mb": round(Path(writer.path).stat().st_size / 1e6, 2) if hasattr(writer, "path") else None,
        "profile": profile, "baud": BAUD, "max_fps": MAX_FPS,
    }


def _summary_ms(values_s) -> dict:
    if not len(values_s):
        return {"median": float("nan"), "p99": float("nan")}
    v = np.asarray(values_s) * 1e3
    return {"median": round(float(np.median(v)), 2), "p99": round(float(np.percentile(v, 99)), 2)}


def run(quick: bool = False) -> dict:
    """Capacity with the view: the loads tried in turn (stopping after the first that fails), then the profile run.
    ``sensors_1khz_no_loss`` is the largest load that passed (0 when even one sensor failed; None without a window)."""
    from imurig.cli.bench._window import NoWindow, display, run_child

    seconds = 3.0 if quick else 8.0
    loads = (1, 2) if quick else LOADS
    out: dict = {"pipeline_scope": "pty -> decode -> record (MCAP: raw reads, JSON samples) -> bias + causal4 -> "
                                   "rig posing -> standard channels (MCAP: /imu per sample, /tf per pose) -> ribbon "
                                   f"view (--lean, {WINDOW[0]}x{WINDOW[1]}) in the real window loop at <= "
                                   f"{MAX_FPS:.0f} fps; {BAUD}-baud lines (virtual: ptys do not pace bytes); the "
                                   "feeder (the devices) runs on the same 2 cores",
                 "pipeline_seconds_per_run": seconds}
    try:
        with display() as name:
            per_load: dict = {}
            for n in loads:
                per_load[str(n)] = run_child(MODULE, ["--child", str(n), str(seconds), *VIEW_ARGS], name)
                if not per_load[str(n)]["ok"]:
                    break
            profiled = None
            if not quick:
                profiled = run_child(MODULE, ["--child", str(PROFILE_SENSORS), str(seconds), "--profile", *VIEW_ARGS],
                                     name)
            # the window as `imurig live` opens it (full scene, MSAA off), one sensor: its frame rate
            default_view = run_child(MODULE, ["--child", "1", str(seconds)], name)
    except NoWindow as exc:
        out["sensors_1khz_no_loss"] = None
        out["pipeline_note"] = str(exc)
        return out
    passed = [int(n) for n, f in per_load.items() if f["ok"]]
    best = max(passed) if passed and passed[0] == loads[0] else 0
    out.update({
        "sensors_1khz_no_loss": best,
        "pipeline_default_view_1_sensor": {k: default_view[k] for k in
                                           ("ok", "fps_median", "frame_interval_ms", "newest_sample_to_frame_ms",
                                            "cpu_us_per_sample")},
        "pipeline_no_loss_at_every_load_tried": len(passed) == len(loads),
        "pipeline_loads": per_load,
        "live_cpu_us_per_sample": {"whole_pipeline_by_load": {n: f["cpu_us_per_sample"] for n, f in per_load.items()}},
    })
    if profiled is not None:
        out["pipeline_profile"] = profiled
    return out


def _table(r: dict) -> str:
    if r.get("sensors_1khz_no_loss") is None:
        return f"whole pipeline: {r.get('pipeline_note', 'not run')}"
    at_least = "at least " if r["pipeline_no_loss_at_every_load_tried"] else ""
    lines = [f"whole live pipeline, 1 kHz sensors kept with no loss and no view stall: {at_least}"
             f"{r['sensors_1khz_no_loss']} ({r['pipeline_scope']})",
             f"{'sensors':>8} {'ok':>5} {'lost':>6} {'fps':>6} {'p99 ms':>7} {'max ms':>7} {'age ms':>7} "
             f"{'CPU µs/sample':>14} {'process %':>10} {'feeder %':>9}"]
    for n, f in r["pipeline_loads"].items():
        lines.append(f"{n:>8} {str(f['ok']):>5} {f['lost']:>6} {f['fps_median']:>6} "
                     f"{f['frame_interval_ms']['p99']:>7} {f['frame_interval_ms']['max']:>7} "
                     f"{f['newest_sample_to_frame_ms']['median']:>7} {f['cpu_us_per_sample']:>14} "
                     f"{f['process_cpu_pct']:>10} {f['feeder_cpu_pct']:>9}")
    d = r["pipeline_default_view_1_sensor"]
    lines.append(f"the window as imurig live opens it (full scene, MSAA off), 1 sensor: {d['fps_median']} fps, frame "
                 f"interval p99 {d['frame_interval_ms']['p99']} ms, ok {d['ok']}")
    prof = r.get("pipeline_profile")
    if prof:
        lines.append(f"where the time goes at {prof['sensors']} sensors (CPU µs per sample; "
                     f"{prof['cpu_us_per_sample']} in all, ok {prof['ok']}):")
        for k, v in prof["stage_cpu_us_per_sample"].items():
            lines.append(f"  {k:52s} {v:8.2f}")
    return "\n".join(lines)


def main(argv: list[str]) -> None:
    if argv[:1] == ["--child"]:
        msaa = int(argv[argv.index("--msaa") + 1]) if "--msaa" in argv else None
        shot = argv[argv.index("--screenshot") + 1] if "--screenshot" in argv else None
        print(json.dumps(one_load(int(argv[1]), float(argv[2]), profile="--profile" in argv, lean="--lean" in argv,
                                  multi_samples=msaa, screenshot=shot)))
        return
    print(_table(run(quick="--quick" in argv)))


if __name__ == "__main__":
    main(sys.argv[1:])
