"""Driving the view: the interactive window loop, offscreen screenshots and movies of a replay.

The window loop is ``show(interactive_update=True)`` then, until the window closes, one ``view.step()`` (the next
pose frame of the stream, drawn) and one ``plotter.update()`` (events + render) per frame. Replays are driven
through their *playback* controls (a ``RigStream`` of a replay: ``seek(t)``, ``position_s``, ``duration_s`` and
its ``clock``: pause, resume, speed), which this module takes by their names alone.
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

from imurig.errors import InputError
from imurig.viz import keys

STEP_S = 0.1
SEEK_S = 5.0
#: how long a replay's window loop sleeps when nothing changed (s): a key or a click waits at most this
IDLE_S = 1.0 / 120.0


class FramePacer:
    """Paces a live view loop: a frame as soon as new samples arrive, but no more often than ``max_fps``, and at
    least ``idle_fps`` so the window stays responsive with no data.

    A fixed 60 Hz grid makes a sample wait up to a whole frame period before its frame even starts; waking on
    arrival bounds the wait by the frame already being drawn. Give :meth:`notify` to the source as its
    ``tap(samples, rx_time_s)`` (it runs on the reader thread and only sets an event).
    """

    def __init__(self, max_fps: float = 120.0, idle_fps: float = 30.0) -> None:
        self.min_interval_s = 1.0 / max_fps
        self.idle_interval_s = 1.0 / idle_fps
        self._wake = threading.Event()
        self._last_frame = float("-inf")

    def notify(self, samples=None, rx_time_s=None) -> None:
        """New data: wake the loop (thread-safe). Called on every read of every port: an event already set is
        left alone (``set`` takes the event's lock and notifies each time: ~0.5-1 µs a sample at 8 × 1 kHz)."""
        if not self._wake.is_set():
            self._wake.set()

    def wait(self) -> None:
        """Block until the next frame is due; call once before each frame."""
        now = time.monotonic()
        earliest = self._last_frame + self.min_interval_s
        if earliest > now:
            time.sleep(earliest - now)
        self._wake.wait(max(0.0, self._last_frame + self.idle_interval_s - time.monotonic()))
        self._wake.clear()
        self._last_frame = time.monotonic()


#: a frame's posing that takes longer than this (s, smoothed wall time) runs ahead, beside the render (StepAhead);
#: below STEP_AHEAD_UNTIL_S it runs in the frame again
STEP_AHEAD_FROM_S = 0.004
STEP_AHEAD_UNTIL_S = 0.002
#: the GIL's switch interval while a step runs ahead (s; Python's default is 0.005): the render's own Python (its
#: observers, the events) then waits at most this long for the worker's turn to end
STEP_AHEAD_SWITCH_S = 0.0005


class StepAhead:
    """The stream's ``step`` (next pose frame) run on a thread of its own while the window renders, once posing
    costs more than :data:`STEP_AHEAD_FROM_S` a frame.

    Why: a frame is posing, drawing and rendering in turn on the window's thread, and the render (the software
    renderer's C++, which lets go of the GIL) leaves Python idle: with 16 sensors × 1 kHz, posing was ~12 ms of a
    ~42 ms frame. Run ahead, the pose frame drawn next is the one posed during the render before; it holds the
    samples that had come when that render started, so a sample that comes later in the render waits one frame
    more. That is why a cheap step (one sensor: ~0.3 ms) stays in the frame, where a sample is drawn at the first
    frame after it came.

    A view wraps its ``frames`` in one (``RibbonView``); the window loop calls :meth:`start` just before it renders
    and :meth:`close` when it ends (``run_window``); the view calls the instance for its next frame (the one posed
    ahead, waited for, or one posed now), and so do a screenshot and a movie, which never start it. An exception in
    the worker comes out of that call. Whatever else touches the stream from the window's thread (the keys, the
    replay's slider) goes through :meth:`guarded` (:func:`guarded`), which waits for a step under way. While its
    thread runs, the GIL's switch interval is :data:`STEP_AHEAD_SWITCH_S` (restored at :meth:`close`): the render's
    observers are Python too and wait out the worker's turns: at 16 sensors the longest frame interval was 61–77 ms
    with it against 82–89 at the default 5 ms (three alternating pairs; frame rates alike).
    """

    def __init__(self, step: Callable, ahead_from_s: float = STEP_AHEAD_FROM_S,
                 ahead_until_s: float = STEP_AHEAD_UNTIL_S) -> None:
        self._step = step
        self.ahead_from_s, self.ahead_until_s = ahead_from_s, ahead_until_s
        self.ahead = False          # posing runs ahead (its smoothed cost passed ahead_from_s)
        self.cost_s = 0.0           # a step's wall time, smoothed
        self.steps_ahead = 0
        self.waited_s = 0.0         # the window's thread waiting for a step under way (s, in all)
        self._go, self._done = threading.Event(), threading.Event()
        self._running = False       # a step is under way (or done and not yet taken)
        self._result = None
        self._error: BaseException | None = None
        self._closing = False
        self._thread: threading.Thread | None = None
        self._switch_s: float | None = None     # the switch interval before the thread started

    def __call__(self):
        """The next pose frame: the one posed ahead (waited for when still under way), else one posed now."""
        if self._running:
            t0 = time.perf_counter()
            self._done.wait()
            self.waited_s += time.perf_counter() - t0
            self._running = False
            result, error, self._result, self._error = self._result, self._error, None, None
            if error is not None:
                raise error
            return result
        t0 = time.perf_counter()
        try:
            return self._step()
        finally:
            self._note(time.perf_counter() - t0)

    def start(self) -> None:
        """The window is about to render: pose the next frame meanwhile, when posing costs enough to be worth it."""
        if not self.ahead or self._running or self._closing:
            return
        if self._thread is None:
            self._switch_s = sys.getswitchinterval()
            sys.setswitchinterval(min(self._switch_s, STEP_AHEAD_SWITCH_S))
            self._thread = threading.Thread(target=self._work, name="imurig step ahead", daemon=True)
            self._thread.start()
        self._running = True
        self._done.clear()
        self._go.set()

    def guarded(self, action: Callable) -> Callable:
        """``action`` run once no step is under way (a key's action that touches the stream)."""
        def run(*args, **kwargs):
            if self._running:
                self._done.wait()
            return action(*args, **kwargs)
        return run

    def close(self) -> None:
        """Wait for a step under way and end the thread."""
        if self._running:
            self._done.wait()
        self._closing = True
        if self._thread is not None:
            self._go.set()
            self._thread.join(timeout=5.0)
        if self._switch_s is not None:
            sys.setswitchinterval(self._switch_s)
            self._switch_s = None

    def _note(self, cost_s: float) -> None:
        self.cost_s = cost_s if self.cost_s == 0.0 else 0.8 * self.cost_s + 0.2 * cost_s
        if self.ahead and self.cost_s < self.ahead_until_s:
            self.ahead = False
        elif not self.ahead and self.cost_s > self.ahead_from_s:
            self.ahead = True

    def _work(self) -> None:
        while True:
            self._go.wait()
            self._go.clear()
            if self._closing:
                return
            t0 = time.perf_counter()
            try:
                self._result = self._step()
            except BaseException as e:          # handed to the window's thread at its next frame
                self._error = e
            self.steps_ahead += 1
            self._note(time.perf_counter() - t0)
            self._done.set()


def settle_heap() -> None:
    """Collect once and move every object alive now (VTK, pyvista and the scene: ~265k) out of the garbage
    collector's reach (``gc.freeze``). A full collection over them takes ~80 ms here, five frames of stall at a
    random moment of a live view; afterwards a full collection only walks what the loop itself made."""
    import gc

    gc.collect()
    gc.freeze()


def guarded(view, action: Callable) -> Callable:
    """``action`` as a key or widget of ``view``'s window runs it: after the step of its stream under way, when its
    frames are posed ahead (:class:`StepAhead`), so that a seek or a tare never meets a step half done."""
    source = getattr(view, "frames_source", None)
    return source.guarded(action) if isinstance(source, StepAhead) else action


def bind_replay_keys(view, playback) -> None:
    """The keys (``imurig.viz.keys``, ``h`` lists them) and the time slider of a replay window. ``playback`` is the
    replay's ``RigStream`` (seek, position, duration, clock; and tare)."""
    pl, clock = view.plotter, playback.clock

    seek = playback.seek

    def step(dt: float) -> str:
        clock.pause()
        target = playback.position_s + dt
        if dt < 0:
            seek(target)
        else:
            clock.seek(min(target, playback.duration_s))
            clock.pause()
        return f"at {min(max(target, 0.0), playback.duration_s):.1f} s"

    def play_pause() -> str:
        if clock.paused:
            clock.resume()
            return "playing"
        clock.pause()
        return "paused"

    def speed(factor: float) -> str:
        clock.set_speed(clock.speed * factor)
        return f"speed x{clock.speed:g}"

    actions = {
        "space": play_pause,
        "plus": lambda: speed(2.0),
        "minus": lambda: speed(0.5),
        "period": lambda: step(STEP_S),
        "comma": lambda: step(-STEP_S),
        "Right": lambda: (clock.seek(min(playback.position_s + SEEK_S, playback.duration_s)), "seek +5 s")[1],
        "Left": lambda: (seek(playback.position_s - SEEK_S), "seek -5 s")[1],
        "Home": lambda: (seek(0.0), "from the start")[1],
        **_view_actions(view, playback),
    }
    keys.bind(pl, {key: guarded(view, action) for key, action in actions.items()}, view.say)
    view.bottom_band = 0.13                 # the slider's band: the legend, help and messages go above it
    view._layout(force=True)
    view.set_help(keys.help_text("replay"))
    view.slider = pl.add_slider_widget(guarded(view, lambda value: seek(float(value))),
                                       [0.0, max(playback.duration_s, 1e-3)],
                                       value=0.0, title="replay (s)", pointa=(0.32, 0.07), pointb=(0.8, 0.07),
                                       interaction_event="end", style="modern", fmt="%.1f",
                                       color="#1b2733", title_height=0.02)


def bind_live_keys(view, stream, recording=None) -> None:
    """The keys of a live window (``imurig.viz.keys``, ``h`` lists them). ``recording`` answers the recording keys:
    ``mark() -> str`` (``m``: a numbered mark into the recording) and ``toggle_pause() -> str`` (``r``); None when
    nothing is recorded. Each waits for a step of the stream under way (:func:`guarded`)."""
    def not_recording() -> str:
        return "not recording (--no-record): nothing to mark or pause"

    actions = {"m": recording.mark if recording is not None else not_recording,
               "r": recording.toggle_pause if recording is not None else not_recording,
               **_view_actions(view, stream)}
    keys.bind(view.plotter, {key: guarded(view, action) for key, action in actions.items()}, view.say)
    view.set_help(keys.help_text("live"))


def _view_actions(view, stream) -> dict:
    """The keys live and replay share: tare (full, heading), follow, help, quit."""
    return {"t": lambda: view.tare(stream, heading_only=False),
            "T": lambda: view.tare(stream, heading_only=True),
            "f": view.toggle_follow,
            "h": view.toggle_help,
            "q": view.request_quit}


def run_window(view, seconds: float | None = None, on_frame=None, pacer: FramePacer | None = None,
               stop: Callable[[], bool] | None = None) -> int:
    """Run the interactive loop until the window is closed (or ``seconds`` pass, or ``stop()`` is true: it is
    checked once a frame, e.g. a signal flag).

    With a ``pacer`` (live sources) a frame is drawn when data arrive (see :class:`FramePacer`); without one
    (replay) frames follow each other as fast as the machine draws them. A turn of the loop in which nothing the
    view draws changed (``view.needs_render`` false: no new pose, no HUD refresh, no message; a pacer's idle
    wake-up, a paused replay) only handles the window's events, which render by themselves when the user turns the
    camera: a software renderer spends ~10 ms of CPU on each frame, taken from the readers and the next frame.
    ``stop()`` returning True ends the loop (checked once a frame: a signal handler sets it), and so does the
    view's ``quit_requested`` (the ``q`` key). Returns the frames rendered."""
    pl = view.plotter
    pl.show(interactive_update=True, auto_close=False)
    settle_heap()
    try:
        return _window_loop(view, seconds, on_frame, pacer, stop)
    finally:
        ahead = getattr(view, "frames_source", None)
        if isinstance(ahead, StepAhead):
            ahead.close()


def _window_loop(view, seconds, on_frame, pacer, stop) -> int:
    pl = view.plotter
    ahead = getattr(view, "frames_source", None)
    ahead = ahead if isinstance(ahead, StepAhead) else None
    t_end = None if seconds is None else time.monotonic() + seconds
    frames = 0
    while not _closed(pl) and not (stop is not None and stop()) and not getattr(view, "quit_requested", False):
        if pacer is not None:
            pacer.wait()
        view.step()
        if on_frame is not None:
            on_frame(view)
        slider = getattr(view, "slider", None)
        if slider is not None and view.playback is not None:
            rep = slider.GetRepresentation()
            if rep.GetValue() != view.playback.position_s:
                rep.SetValue(view.playback.position_s)
                view.needs_render = True
        if getattr(view, "needs_render", True):
            if ahead is not None:
                ahead.start()                      # the next frame is posed while this one renders
            pl.update(1, force_redraw=True)
            view.needs_render = False
            frames += 1
        else:
            pl.iren.process_events()
            if pacer is None:
                time.sleep(IDLE_S)         # a paused replay: no render to wait for, so do not spin
        if t_end is not None and time.monotonic() >= t_end:
            break
    if not _closed(pl):
        pl.close()
    return frames


def _closed(pl) -> bool:
    return pl.render_window is None or getattr(pl, "_closed", False) or pl.iren is None


def screenshot_at(view, playback, t_s: float | None, path: str | Path) -> None:
    """Everything up to replay position ``t_s`` (s; None: the end), camera aimed at the trail, saved as PNG."""
    t = playback.duration_s if t_s is None else t_s
    if not 0.0 <= t <= playback.duration_s + 1e-9:
        raise InputError(f"replay position {t_s:g} s is outside the replay (0 to {playback.duration_s:.2f} s)",
                         param="at")
    _check_output(path)
    playback.seek(t)
    playback.clock.pause()
    view.step()
    view.aim_camera()
    view.save_screenshot(path)


def movie_span(duration_s: float, start_s: float | None = None, length_s: float | None = None
               ) -> tuple[float, float]:
    """(start, end) replay positions in s of a movie from ``start_s`` (default 0) for ``length_s`` s of replay
    (default: to the end), clipped to the replay; raises :class:`InputError` for a start outside it."""
    start = 0.0 if start_s is None else float(start_s)
    if not 0.0 <= start <= duration_s + 1e-9:
        raise InputError(f"movie start {start:g} s is outside the replay (0 to {duration_s:.2f} s)", param="at")
    end = duration_s if length_s is None else min(start + float(length_s), duration_s)
    return min(start, duration_s), end


def write_movie(view, playback, path: str | Path, speed: float, fps: int = 30, start_s: float | None = None,
                end_s: float | None = None, progress=None) -> int:
    """Render the replay from ``start_s`` (default 0) to ``end_s`` (default: the end) at ``speed`` × real time to
    an MP4 or GIF.

    Frame k shows replay position ``start_s + k·speed/fps``, with everything before it drawn as a screenshot there
    would; the HUD says it plays (``xspeed``). The camera is aimed once, at the trail up to the end.
    ``progress(frames_done, frames_total)`` is called after each frame. Returns the number of frames.
    """
    import imageio.v2 as imageio

    start = 0.0 if start_s is None else max(0.0, min(start_s, playback.duration_s))
    end = playback.duration_s if end_s is None else max(start, min(end_s, playback.duration_s))
    _check_output(path)
    suffix = Path(path).suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise InputError(f"{path}: a movie is a .mp4 or .gif file", param="movie")
    playback.seek(end)
    view.step()
    view.aim_camera()
    playback.seek(start)
    n = int(np.floor((end - start) * fps / speed + 1e-9)) + 1
    kwargs = {"fps": fps, "macro_block_size": 8} if suffix == ".mp4" else {"duration": 1000.0 / fps, "loop": 0}
    view.movie_speed = speed
    try:
        with imageio.get_writer(str(path), **kwargs) as writer:
            for k in range(n):
                playback.clock.seek(min(start + k * speed / fps, end))
                playback.clock.pause()
                view.step()
                writer.append_data(view.image())
                if progress is not None:
                    progress(k + 1, n)
    finally:
        view.movie_speed = None
    return n


def _check_output(path: str | Path) -> None:
    p = Path(path)
    if not p.parent.exists():
        raise InputError(f"{p}: folder {p.parent} does not exist")
