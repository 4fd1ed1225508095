"""Driving the view: the interactive window loop, offscreen screenshots and movies of a replay.

The window loop is ``show(interactive_update=True)`` then, until the window closes, one ``view.step()`` (drain,
integrate, append) and one ``plotter.update()`` (events + render) per frame.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from imurig.errors import InputError
from viz.sources import ReplaySource

STEP_S = 0.1
SEEK_S = 5.0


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
        """New data: wake the loop (thread-safe)."""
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


def settle_heap() -> None:
    """Collect once and move every object alive now (VTK, pyvista and the scene: ~265k) out of the garbage
    collector's reach (``gc.freeze``). A full collection over them takes ~80 ms here, five frames of stall at a
    random moment of a live view; afterwards a full collection only walks what the loop itself made."""
    import gc

    gc.collect()
    gc.freeze()


def bind_replay_keys(view, source: ReplaySource) -> None:
    """Keyboard shortcuts and the time slider of a replay window (see ``viz.view.HELP_TEXT``)."""
    pl, clock = view.plotter, source.clock

    seek = view.seek

    def step(dt: float) -> None:
        clock.pause()
        target = source.position_s + dt
        if dt < 0:
            seek(target)
        else:
            clock.seek(min(target, source.duration_s))
            clock.pause()

    pl.add_key_event("space", lambda: clock.resume() if clock.paused else clock.pause())
    pl.add_key_event("plus", lambda: clock.set_speed(clock.speed * 2))
    pl.add_key_event("minus", lambda: clock.set_speed(clock.speed / 2))
    pl.add_key_event("period", lambda: step(STEP_S))
    pl.add_key_event("comma", lambda: step(-STEP_S))
    pl.add_key_event("Right", lambda: clock.seek(min(source.position_s + SEEK_S, source.duration_s)))
    pl.add_key_event("Left", lambda: seek(source.position_s - SEEK_S))
    pl.add_key_event("Home", lambda: seek(0.0))
    pl.add_key_event("f", view.toggle_follow)
    pl.add_key_event("h", view.toggle_help)
    view.slider = pl.add_slider_widget(lambda value: seek(float(value)), [0.0, max(source.duration_s, 1e-3)],
                                       value=0.0, title="replay (s)", pointa=(0.32, 0.07), pointb=(0.8, 0.07),
                                       interaction_event="end", style="modern", fmt="%.1f",
                                       color="#1b2733", title_height=0.02)


def run_window(view, seconds: float | None = None, on_frame=None, pacer: FramePacer | None = None) -> int:
    """Run the interactive loop until the window is closed (or ``seconds`` pass). Returns frames drawn.

    With a ``pacer`` (live sources) a frame is drawn when data arrive (see :class:`FramePacer`); without one
    (replay) frames follow each other as fast as the machine draws them."""
    pl = view.plotter
    pl.show(interactive_update=True, auto_close=False)
    settle_heap()
    t_end = None if seconds is None else time.monotonic() + seconds
    frames = 0
    while not _closed(pl):
        if pacer is not None:
            pacer.wait()
        view.step()
        if on_frame is not None:
            on_frame(view)
        slider = getattr(view, "slider", None)
        if slider is not None and hasattr(view.source, "position_s"):
            slider.GetRepresentation().SetValue(view.source.position_s)
        pl.update(1, force_redraw=True)
        frames += 1
        if t_end is not None and time.monotonic() >= t_end:
            break
    if not _closed(pl):
        pl.close()
    return frames


def _closed(pl) -> bool:
    return pl.render_window is None or getattr(pl, "_closed", False) or pl.iren is None


def screenshot_at(view, source: ReplaySource, t_s: float | None, path: str | Path) -> None:
    """Everything up to replay position ``t_s`` (s; None: the end), camera aimed at the trail, saved as PNG."""
    t = source.duration_s if t_s is None else t_s
    if not 0.0 <= t <= source.duration_s + 1e-9:
        raise InputError(f"--at {t_s:g} is outside the replay (0 to {source.duration_s:.2f} s)")
    _check_output(path)
    view.seek(t)
    source.clock.pause()
    view.step()
    view.aim_camera()
    view.save_screenshot(path)


def write_movie(view, source: ReplaySource, path: str | Path, speed: float, fps: int = 30,
                end_s: float | None = None, progress=None) -> int:
    """Render the replay from 0 to ``end_s`` (default: the end) at ``speed`` × real time to an MP4 or GIF.

    Frame k shows replay position ``k·speed/fps``. The camera is aimed once, at the whole replay's trail.
    ``progress(frames_done, frames_total)`` is called after each frame. Returns the number of frames.
    """
    import imageio.v2 as imageio

    end = source.duration_s if end_s is None else min(end_s, source.duration_s)
    _check_output(path)
    suffix = Path(path).suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise InputError(f"{path}: --movie takes a .mp4 or .gif file name")
    view.seek(end)
    view.step()
    view.aim_camera()
    view.seek(0.0)
    n = int(np.floor(end * fps / speed)) + 1
    kwargs = {"fps": fps, "macro_block_size": 8} if suffix == ".mp4" else {"duration": 1000.0 / fps, "loop": 0}
    with imageio.get_writer(str(path), **kwargs) as writer:
        for k in range(n):
            source.clock.seek(min(k * speed / fps, end))
            source.clock.pause()
            view.step()
            writer.append_data(view.image())
            if progress is not None:
                progress(k + 1, n)
    return n


def _check_output(path: str | Path) -> None:
    p = Path(path)
    if not p.parent.exists():
        raise InputError(f"{p}: folder {p.parent} does not exist")
