"""The whole live pipeline's capacity: N simulated 1 kHz sensors through ptys, decoded, recorded, estimated, posed
as a rig and drawn in the real window loop, as ``imurig live`` runs them.

Per load (N sensors) one run in a child process with a real X window (the user's display or an Xvfb,
``cli/bench/_window.py``):

- a separate feeder process plays N Xsens MTi's at 1 kHz (MTData2: counter, SampleTimeFine, rate of turn,
  acceleration: 47-byte frames, BROAD trial 07's motion), one pty each, written every 1 ms;
- :class:`~imurig.drivers.serial_source.SerialSource` per pty at 921600 baud (a pty does not pace bytes, so the line
  rate is virtual; 921600 baud carries 92 kB/s, twice a 1 kHz stream's 47 kB/s), every source recording into one
  MCAP file (raw reads: as ``imurig live`` records, no JSON copy of each sample);
- the stream as ``imurig live`` builds it when it records (its default; :func:`imurig.cli.sessions.live.live_stream`):
  a :class:`~imurig.rig.stream.RigStream` (gyro estimator, causal4, online bias: the live defaults) over a rig of N
  pointers, each device clock on the host clock, writing the standard channels of what it poses into the same file
  (``/imu/<sensor>`` per sample, ``/tf`` per pose: :class:`~imurig.rig.channels.writer.StreamRecorder`);
- :class:`~imurig.viz.view.RibbonView` in a real window driven by :func:`imurig.viz.run.run_window`, paced by
  live's :class:`~imurig.viz.run.FramePacer` (a frame as soon as data arrive, at most 120 a second), with the view
  options ``imurig live`` gives it (:data:`VIEWS`: its default window, full scene and 6 s trail, and ``--lean``).

A load passes when nothing is lost (every frame sent reaches the stream, device counters consecutive, no queue
overflow, no checksum error, no pty overrun: :func:`loss_verdict`) and the view does not stall: at least 30
frames/s median and no frame interval over 100 ms after the first second (:func:`frame_verdict`). Each load runs
:data:`RUNS` times in each view, the views alternating; :func:`summarise_runs` keeps every run, the median and the
worst, and a load passes "in every run" or "in the median run". Figures per run: frames/s,
frame interval p99 and max, CPU per sample
of the whole process, the newest drained sample's age when its frame is on screen (device due time → the window's
``EndEvent``, after the buffer swap), and the time split by stage (GUI thread: stream, draw, render and events;
reader threads; the rest of the process: the software renderer's threads, the recorder's flush timer), and that
CPU split into what grows with the samples (the readers) and what grows with the frames (``cpu_split``). One more
run at :data:`PROFILE_SENSORS` times the readers' decode and record calls one by one (``profile``).

Run ``python -m imurig.cli.bench.pipeline [--quick]`` for a table; ``--child N SECONDS [--profile] [--lean]
[--msaa K] [--screenshot PNG]`` is one run (it needs a display).
"""
from __future__ import annotations

import json
import multiprocessing
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from imurig.cli.bench._data import bundled_file

RATE_HZ = 1000.0
BAUD = 921600
FRAME_BYTES = 47                 # what SimulatedXsens sends a sample
MIN_FPS = 30.0                   # no stall: median frames/s at least this ...
MAX_FRAME_INTERVAL_S = 0.1       # ... and no frame interval longer than this (after the first second)
SETTLE_S = 1.0
DRAIN_TIMEOUT_S = 5.0            # what has not arrived this long after the feeder stopped is lost
WINDOW = (1024, 768)             # the live command's default size
LOADS = (1, 2, 4, 8, 12, 16)
PROFILE_SENSORS = 8
MODULE = "imurig.cli.bench.pipeline"      # this module, as its window children run it (python -m)
MOTION_LOG = str(bundled_file("replay_logs/broad07_xsens.mcap"))
#: the views of the capacity runs, by name: the window as `imurig live` opens it (full scene, 6 s fading trail,
#: frames paced at <= 120 a second, MSAA off) and `imurig live --lean` beside it (no shaded sphere or gradient,
#: unlit trails); both through the live command's own option parsing (:func:`live_view_options`)
VIEWS = {"default": [], "lean": ["--lean"]}
#: runs of each load and view (alternating views within a load): a figure holds when it holds in every run
RUNS = 3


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
    """Wraps a callable, summing its wall time and the calling thread's CPU time (``cpu_s``; ``cpu_here_s``: of the
    calls on the thread that made it, the window's, where the others ran ahead: ``viz.run.StepAhead``)."""

    def __init__(self, fn) -> None:
        self.fn = fn
        self.wall_s = 0.0
        self.cpu_s = 0.0
        self.cpu_here_s = 0.0
        self.wall_here_s = 0.0
        self.calls = 0
        self._here = threading.get_ident()

    def __call__(self, *args, **kwargs):
        w0, c0 = time.perf_counter(), time.thread_time()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.wall_s += time.perf_counter() - w0
            cpu = time.thread_time() - c0
            self.cpu_s += cpu
            if threading.get_ident() == self._here:
                self.cpu_here_s += cpu
                self.wall_here_s += time.perf_counter() - w0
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


def frame_verdict(frame_end_s, t_from_s: float, t_to_s: float) -> dict:
    """Whether the view kept up, from the times its frames were on screen (s): the frames ending in
    ``[t_from_s, t_to_s]``, their median rate (frames/s: 1 / median interval), the interval p99 and max (ms), and
    ``stall_free``: median at least :data:`MIN_FPS` and no interval over :data:`MAX_FRAME_INTERVAL_S`."""
    ends = np.array([t for t in frame_end_s if t_from_s <= t <= t_to_s])
    if len(ends) < 2:
        return {"fps_median": 0.0, "frame_interval_ms": {"p99": float("nan"), "max": float("nan")},
                "stall_free": False}
    intervals = np.diff(ends)
    fps = 1.0 / float(np.median(intervals))
    worst = float(intervals.max())
    return {"fps_median": round(fps, 1),
            "frame_interval_ms": {"p99": round(float(np.percentile(intervals, 99)) * 1e3, 2),
                                  "max": round(worst * 1e3, 2)},
            "stall_free": fps >= MIN_FPS and worst <= MAX_FRAME_INTERVAL_S}


def loss_verdict(sent: int, received: int, queue_dropped: int = 0, checksum_errors: int = 0,
                 overrun_bytes: int = 0, counter_breaks: int = 0) -> bool:
    """No sample lost: every frame sent reached the stream, none dropped from a queue, no checksum error, no pty
    overrun, the device counters consecutive."""
    return sent == received and not (queue_dropped or checksum_errors or overrun_bytes or counter_breaks)


def summarise_runs(runs: list[dict]) -> dict:
    """The runs of one load and view (each ``one_load``'s figures): every run, the median run (by frames/s; the
    middle one, the lower of two), the worst run (a failing one first, then the slowest), and whether the load
    passed in every run and in the median run."""
    by_fps = sorted(runs, key=lambda r: r["fps_median"])
    median = by_fps[(len(by_fps) - 1) // 2]
    worst = min(runs, key=lambda r: (r["ok"], r["fps_median"]))
    return {"runs": runs, "median": median, "worst": worst, "ok_every_run": all(r["ok"] for r in runs),
            "ok_median_run": median["ok"]}


def capacity(per_load: dict, key: str) -> int:
    """The largest load (sensors) of ``per_load`` ({sensors: summary}, lightest first) that passed by ``key``
    (``ok_every_run``, ``ok_median_run``) with every lighter load passing too; 0 when the lightest failed."""
    best = 0
    for n, summary in per_load.items():
        if not summary[key]:
            break
        best = int(n)
    return best


def live_view_options(lean: bool, title: str):
    """The view options ``imurig live`` gives its window by default (``--lean`` with ``lean``): the live command's
    own options, parsed from nothing but that."""
    import argparse

    from imurig.cli.sessions.view_options import add_view_options, view_options

    parser = argparse.ArgumentParser()
    add_view_options(parser, live=True)
    args = parser.parse_args(["--lean"] if lean else [])
    args.colour = None
    return view_options(args, offscreen=False, title=title)


def one_load(n_sensors: int, seconds: float, profile: bool = False, lean: bool = False,
             multi_samples: int | None = None, screenshot: str | None = None) -> dict:
    """One run of the whole pipeline with ``n_sensors`` (module docstring); needs a display (a real window).
    ``screenshot``: save the window's last frame there (PNG), to see what the run drew."""
    from imurig.cli.bench._window import x_server_cpu_s
    from imurig.cli.sessions.live import live_stream
    from imurig.drivers.pty_feeder import feed_sensors_process
    from imurig.drivers.read_loop import ReadLoop
    from imurig.drivers.recording import RecordingWriter
    from imurig.drivers.serial_source import SerialSource
    from imurig.rig.model import default_rig, pointers_rig
    from imurig.rig.stream import StreamParams
    from imurig.viz.run import FramePacer, run_window
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView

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
        pacer = FramePacer()                       # live's: a frame on data, at most 120 a second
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
        view = RibbonView(plotter, rig, live_view_options(lean, f"bench {n_sensors} × 1 kHz"), frames=stream_stage)
        ahead = view.frames_source                 # (the view's StepAhead: posing beside the render, as live)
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

        cpu0, main0, x0 = time.process_time(), time.thread_time(), x_server_cpu_s()
        state["t0"] = time.monotonic() + 0.5       # the window opens meanwhile
        parent.send(("go", state["t0"]))
        frames = run_window(view, seconds=seconds + 30.0, pacer=pacer, stop=stop)
        cpu = time.process_time() - cpu0
        main_cpu = time.thread_time() - main0
        x1 = x_server_cpu_s()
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
    frames_ok = frame_verdict(frame_end, state["t0"] + SETTLE_S, state["t0"] + wall)
    fps, stall_free = frames_ok["fps_median"], frames_ok["stall_free"]
    lost = sent - received
    drops = sum(s.queue_dropped for s in statuses)
    checksum = sum(s.checksum_errors for s in statuses)
    overrun = sum(counts["overrun_bytes"])
    breaks = sum(c.breaks for c in counted.values())
    no_loss = loss_verdict(sent, received, drops, checksum, overrun, breaks)
    readers = sum(src.thread_cpu_s for src in sources.values()) + read_loop.thread_cpu_s
    counting = sum(c.cpu_s for c in counted.values())
    stream_s = stream_stage.cpu_s - counting
    stream_ahead_s = stream_stage.cpu_s - stream_stage.cpu_here_s     # on StepAhead's thread
    draw_s = draw_stage.cpu_s - stream_stage.cpu_here_s
    render_s = render_stage.cpu_s
    per = 1e6 / max(received, 1)                  # s of CPU -> µs per sample
    stages = {"reader_threads": readers * per, "stream (bias, estimator, posing, standard channels)": stream_s * per,
              "draw (trail, bodies, HUD)": draw_s * per, "render + events (GUI thread)": render_s * per,
              "GUI thread other (loop, pacing, bench counting)":
                  (main_cpu - (stream_s - stream_ahead_s) - draw_s - render_s) * per,
              "other threads (software renderer, recorder timer)": (cpu - main_cpu - readers - stream_ahead_s) * per}
    if profile:
        decode = sum(st.cpu_s for st in decode_stages.values())
        stages["reader: decode"] = decode * per
        stages["reader: record (raw reads)"] = recorder.cpu_s * per
        stages["reader: read, queue, clock map"] = (readers - decode - recorder.cpu_s) * per
    return {
        "sensors": n_sensors, "seconds": round(wall, 2), "sent": sent, "received": received, "lost": lost,
        "counter_breaks": breaks, "queue_dropped": drops, "checksum_errors": checksum, "overrun_bytes": overrun,
        "no_loss": no_loss, "stall_free": stall_free, "ok": no_loss and stall_free,
        "view": "lean" if lean else "default",
        "frames": frames, "fps_median": fps, "frame_interval_ms": frames_ok["frame_interval_ms"],
        "newest_sample_to_frame_ms": _summary_ms(ages[int(len(ages) * 0.1):]),
        "cpu_us_per_sample": round(cpu * per, 2),
        # what grows with the samples (the readers: read, decode, record, queue) and what grows with the frames (the
        # GUI thread: stream steps, draw, render; the renderer's threads), the latter also per sample and per frame
        "cpu_split": {"per_sample_work_us_per_sample": round(readers * per, 2),
                      "per_frame_work_us_per_sample": round((cpu - readers) * per, 2),
                      "per_frame_work_ms_per_frame": round(1e3 * (cpu - readers) / max(frames, 1), 3)},
        "process_cpu_pct": round(100 * cpu / wall, 1),
        "process_cpu_pct_per_sensor": round(100 * cpu / wall / n_sensors, 1),
        "feeder_cpu_pct": round(100 * counts["feeder_cpu_s"] / wall, 1),
        # the private Xvfb's CPU meanwhile (it copies every frame the software renderer makes): outside the process,
        # on the same 2 cores; None on a display of the user's
        "x_server_cpu_pct": None if x0 is None or x1 is None else round(100 * (x1 - x0) / wall, 1),
        "stage_cpu_us_per_sample": {k: round(v, 2) for k, v in stages.items()},
        "stage_wall_ms_per_frame": {"stream": round(1e3 * (stream_stage.wall_s) / max(frames, 1), 3),
                                    "draw": round(1e3 * (draw_stage.wall_s - stream_stage.wall_here_s - ahead.waited_s)
                                                  / max(frames, 1), 3),
                                    "render + events": round(1e3 * render_stage.wall_s / max(frames, 1), 3),
                                    "waiting for the step ahead": round(1e3 * ahead.waited_s / max(frames, 1), 3)},
        "steps_ahead": ahead.steps_ahead,
        "recording_mb": round(Path(writer.path).stat().st_size / 1e6, 2) if hasattr(writer, "path") else None,
        "profile": profile, "baud": BAUD, "max_fps": round(1.0 / pacer.min_interval_s, 1),
    }


def _summary_ms(values_s) -> dict:
    if not len(values_s):
        return {"median": float("nan"), "p99": float("nan")}
    v = np.asarray(values_s) * 1e3
    return {"median": round(float(np.median(v)), 2), "p99": round(float(np.percentile(v, 99)), 2)}


def run(quick: bool = False) -> dict:
    """Capacity with the view: each load run :data:`RUNS` times in each view of :data:`VIEWS` (the views
    alternating), lightest first, stopping after the first load whose median run fails in every view; then the
    profile run. ``sensors_1khz_no_loss`` is the headline: the largest load that passed in every run of the
    default view (0 when even one sensor failed; None without a window)."""
    from imurig.cli.bench._window import NoWindow, display, run_child

    seconds = 3.0 if quick else 8.0
    loads = (1, 2) if quick else LOADS
    n_runs = 1 if quick else RUNS
    out: dict = {"pipeline_scope": "pty -> decode -> record (MCAP: raw reads) -> bias + VQF -> rig posing -> "
                                   "standard channels (MCAP: /imu per sample, /tf per pose) -> ribbon view "
                                   f"({WINDOW[0]}x{WINDOW[1]}, as imurig live opens it: full scene, 6 s trail, <= 120 "
                                   "fps; and --lean) in the real window loop; "
                                   f"{BAUD}-baud lines (virtual: ptys do not pace bytes); the feeder (the devices) "
                                   "runs on the same 2 cores",
                 "pipeline_seconds_per_run": seconds, "pipeline_runs_per_load": n_runs}
    try:
        with display() as name:
            views: dict = {v: {} for v in VIEWS}
            for n in loads:
                runs: dict = {v: [] for v in VIEWS}
                for _ in range(n_runs):
                    for v, view_args in VIEWS.items():
                        runs[v].append(run_child(MODULE, ["--child", str(n), str(seconds), *view_args], name))
                for v in VIEWS:
                    views[v][str(n)] = summarise_runs(runs[v])
                if not any(views[v][str(n)]["ok_median_run"] for v in VIEWS):
                    break
            profiled = None
            if not quick:
                profiled = run_child(MODULE, ["--child", str(PROFILE_SENSORS), str(seconds), "--profile"], name)
    except NoWindow as exc:
        out["sensors_1khz_no_loss"] = None
        out["pipeline_note"] = str(exc)
        return out
    by_view = {v: {"sensors_1khz_every_run": capacity(per_load, "ok_every_run"),
                   "sensors_1khz_median_run": capacity(per_load, "ok_median_run"),
                   "loads_tried": [int(n) for n in per_load], "loads": per_load} for v, per_load in views.items()}
    default = by_view["default"]
    out.update({
        "sensors_1khz_no_loss": default["sensors_1khz_every_run"],
        "pipeline_no_loss_at_every_load_tried": default["sensors_1khz_every_run"] == loads[-1],
        "pipeline_views": by_view,
        "live_cpu_us_per_sample": {"whole_pipeline_by_load": {
            v: {n: {"median": f["median"]["cpu_us_per_sample"], "worst": max(r["cpu_us_per_sample"] for r in f["runs"])}
                for n, f in per_view["loads"].items()} for v, per_view in by_view.items()}},
    })
    if profiled is not None:
        out["pipeline_profile"] = profiled
    return out


def _table(r: dict) -> str:
    if r.get("sensors_1khz_no_loss") is None:
        return f"whole pipeline: {r.get('pipeline_note', 'not run')}"
    lines = [f"whole live pipeline, 1 kHz sensors kept with no loss and no view stall in every one of "
             f"{r['pipeline_runs_per_load']} runs (default view): {r['sensors_1khz_no_loss']} ({r['pipeline_scope']})",
             f"{'view':>8} {'sensors':>8} {'every run':>10} {'median run':>11} {'fps (each run)':>22} "
             f"{'max interval ms (each)':>24} {'CPU µs/sample (each)':>24}"]
    for v, per_view in r["pipeline_views"].items():
        for n, f in per_view["loads"].items():
            each = f["runs"]
            lines.append(f"{v:>8} {n:>8} {str(f['ok_every_run']):>10} {str(f['ok_median_run']):>11} "
                         f"{' '.join(str(x['fps_median']) for x in each):>22} "
                         f"{' '.join(str(round(x['frame_interval_ms']['max'])) for x in each):>24} "
                         f"{' '.join(str(round(x['cpu_us_per_sample'])) for x in each):>24}")
        lines.append(f"{v:>8}: every run {per_view['sensors_1khz_every_run']}, median run "
                     f"{per_view['sensors_1khz_median_run']} sensors")
    prof = r.get("pipeline_profile")
    if prof:
        lines.append(f"where the time goes at {prof['sensors']} sensors, default view (CPU µs per sample; "
                     f"{prof['cpu_us_per_sample']} in all, {prof['fps_median']} fps, ok {prof['ok']}; per-sample work "
                     f"{prof['cpu_split']['per_sample_work_us_per_sample']}, per-frame work "
                     f"{prof['cpu_split']['per_frame_work_us_per_sample']} = "
                     f"{prof['cpu_split']['per_frame_work_ms_per_frame']} ms a frame; the process "
                     f"{prof['process_cpu_pct']} % of a core, the feeder {prof['feeder_cpu_pct']} %, the X server "
                     f"{prof.get('x_server_cpu_pct')} %):")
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
