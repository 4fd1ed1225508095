"""The real-time ribbon view: it draws the pose frames of a rig stream, live or replayed.

Once per frame :meth:`RibbonView.step` takes the next :class:`imurig.rig.stream.PoseFrame` from ``frames`` (the
stream's ``step``) and :meth:`RibbonView.draw` appends only the new rings to each traced point's trail
(:class:`imurig.viz.trail.StreamingSweep`), moves the body frames and labels and rewrites the HUD; the caller
renders. The view knows nothing of ports or decoders: what it shows of them comes in the frame's status. The same
view renders offscreen for screenshots, movies, tests and the benchmark.

What makes the scene legible:

- a **time window** (``ViewOptions.trail_s``): only the last seconds of each trail are drawn, older parts fading
  towards the background (``viz.colour.Painter``), so a long session is not one tangle in which later layers hide
  earlier ones; None draws everything (a screenshot of the whole log);
- **a colour per traced point** in a rig (or, colouring by a value, one map per point: its own hue from pale to
  dark), a legend and labels at every point and body, so it is plain which point drew which ribbon; one point is
  coloured by time, angular speed or error through one colour map with its bar;
- a scene **scaled to the rig** (``viz.rig_scene``: spheres of reach only for pointers; a floor grid for a rig) and
  a camera that frames what was drawn;
- **text laid out for the window**: the HUD (one block per sensor) goes under the title when they would meet, and
  the sizes follow the window.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from imurig.rig.estimate.bias import SEARCHING
from imurig.rig.stream import PoseFrame, SensorStatus
from imurig.viz import colour, scene
from imurig.viz.backdrop import Backdrop
from imurig.viz.keys import MESSAGE_S
from imurig.viz.rig_scene import PATH_COLOUR, RigScene
from imurig.viz.run import StepAhead

COLOUR_MODES = {"time": "time (s)", "speed": "speed (deg/s)", "error": "error (deg)", "point": ""}
#: trail window (s) of a window, live or replayed, when the command line is not told otherwise
DEFAULT_TRAIL_S = 6.0

#: up to this many sensors the HUD gives each a block of 3-5 lines; more get a line each (16 blocks of 3 lines
#: filled a 1024x768 window's height and covered the rig)
HUD_BLOCKS_UP_TO = 4
#: where the corner axes go (normalised viewport), unless a wide HUD reaches down over them
AXES_VIEWPORT = (0.0, 0.72, 0.12, 0.88)
#: the smallest font (px) the HUD shrinks to in a small window before its lines are cut
HUD_MIN_FONT = 8
HELP_TEXT = "h: help"          # what the help corner says until h is pressed (only where keys are bound)


def round_ceiling(value: float) -> float:
    """The smallest of 1, 2, 5 × 10^k that is ≥ ``value`` (> 0): the colour range's steps while streaming."""
    exponent = math.floor(math.log10(value))
    for mantissa in (1.0, 2.0, 5.0, 10.0):
        candidate = mantissa * 10.0 ** exponent
        if candidate >= value * (1 - 1e-12):
            return candidate
    return 10.0 ** (exponent + 1)


def bar_labels(top: float) -> tuple[int, str]:
    """(number of labels, printf format) for a colour bar from 0 to ``top``. A round ``top`` (1, 2, 5 × 10^k) gets
    labels at round steps (a fifth of 1 and 5 × 10^k, a quarter of 2 × 10^k); any other, five labels with two
    significant digits at the top."""
    exponent = math.floor(math.log10(top))
    mantissa = top / 10.0 ** exponent
    if not any(abs(mantissa - m) < 1e-9 for m in (1.0, 2.0, 5.0)):
        return 5, f"%.{max(0, 1 - exponent)}f"
    n_steps = 4 if abs(mantissa - 2.0) < 1e-9 else 5
    step_exponent = exponent - 1 if mantissa < 5 else exponent   # 1 -> 0.2, 2 -> 0.5, 5 -> 1 (× 10^k)
    return n_steps + 1, f"%.{max(0, -step_exponent)}f"


@dataclass
class ViewOptions:
    """What the view draws. ``width`` and ``tube_radius`` are shares of the rig's reach (the unit pointer's
    length); ``colour`` is one of :data:`COLOUR_MODES` (None: ``time`` for one traced point, ``point`` for
    several; error needs a reference in the stream, ``error_label`` names its kind); ``trail_s`` the trails'
    time window in s (None: everything); ``paths`` the ribbons of each point: ``frame`` (frame-driven) and/or
    ``parallel`` (the parallel-transport ribbon of its path); ``still``: a picture of a whole replay (a closed path
    gets the loop correction); ``time_origin_s``: the HUD's ``t = 0`` (None: the first pose drawn)."""

    colour: str | None = None
    width: float = 0.09
    tube: bool = False
    tube_radius: float = 0.03
    follow: bool = False
    recent_capacity: int = 1024     # rings at full resolution (the newest ~1 s at 1 kHz)
    frozen_budget: int = 6000       # decimated rings the trails draw together before their older parts are thinned
    #                                 (each an equal share, that of two trails at most): keeps a frame flat
    title: str = "imurig"
    show_help: bool = False
    lean: bool = False        # no shaded sphere or gradient, unlit trail, world axes drawn in the scene: cheaper frames
    hud_interval_s: float = 0.1   # the HUD text is re-rasterised (and old trails faded) at most this often
    speed_range_dps: float = 720.0
    trail_s: float | None = None
    labels: bool = True
    paths: tuple[str, ...] = ("frame",)
    still: bool = False
    error_label: str = "error"
    #: the time the HUD's ``t`` counts from (s, on the frames' clock); None: the first pose drawn since a restart
    time_origin_s: float | None = None


class RibbonView:
    """The scene of a rig and its per-frame update.

    Parameters
    ----------
    plotter : a ``pyvista.Plotter`` (see :func:`imurig.viz.scene.new_plotter`).
    rig : the ``imurig.rig.model.Rig`` whose frames are drawn.
    options : :class:`ViewOptions`.
    frames : the source of pose frames for :meth:`step` (a ``RigStream.step``), or None (call :meth:`draw`).
    playback : a replay's controls, shown in the HUD (``position_s``, ``duration_s`` and a ``clock`` with
        ``paused`` and ``speed``), or None live.
    """

    def __init__(self, plotter, rig, options: ViewOptions | None = None,
                 frames: Callable[[], PoseFrame] | None = None, playback=None):
        self.plotter = plotter
        self.rig = rig
        self.options = options or ViewOptions()
        o = self.options
        n_points = sum(len(b.points) for b in rig.bodies)
        if o.colour is None:
            o.colour = "time" if n_points <= 1 else "point"
        if o.colour not in COLOUR_MODES:
            raise ValueError(f"colour must be one of {', '.join(COLOUR_MODES)}, got {o.colour!r}")
        if o.trail_s is not None and not o.trail_s > 0:
            raise ValueError(f"trail_s must be > 0 s or None, got {o.trail_s}")
        # posed beside the render when posing costs a few ms a frame (many sensors: run_window starts it)
        self.frames_source = frames if frames is None or isinstance(frames, StepAhead) else StepAhead(frames)
        self.playback = playback
        self.frames_drawn = 0          # how many frames draw() has taken so far
        #: whether anything drawn changed since the window loop last rendered (it skips the render otherwise:
        #: on a software renderer a frame costs ~10 ms of CPU however little changed); the loop clears it
        self.needs_render = True
        self.status: tuple[SensorStatus, ...] = ()
        self.held_poses = 0
        self.lead = ""                      # whose sample times the rig is posed at ("" with one sensor)
        self.last_frame: PoseFrame | None = None
        #: a line the HUD ends with (the live command's recording state), or None
        self.status_line: Callable[[], str] | None = None
        #: a movie's speed: its frames are drawn with the clock paused at each, but the movie plays at this speed
        #: (the HUD says ``xS``, not ``paused``); None for a window or a still
        self.movie_speed: float | None = None
        self.quit_requested = False
        self.help_text = ""                 # the keys (set when they are bound); "" shows no help corner
        #: share of the window's height kept free at the bottom (a replay window's slider)
        self.bottom_band = 0.0
        self._messages: list[tuple[str, float]] = []
        self._t_zero: float | None = None
        self._t_last: float | None = None
        self._value_max = 1e-3
        self._hud_time = -math.inf
        self._hud_due = False            # the HUD's text waits for the next frame (draw)
        self._layout_size: tuple[int, int] | None = None
        self._hud_full = ""                 # the HUD's text before it is fitted to the window
        self._hud_head = 0
        self._hud_fs = 11
        self._title_fitted: tuple[int, int, str] | None = None
        self._build_scene()

    # ------------------------------------------------------------------ scene
    @property
    def many_points(self) -> bool:
        return len(self.rig_scene.point_body) > 1

    def actor(self, name: str):
        """The scene's actor of that name (``trails_recent``, ``reach_grid``, ...), in the view's renderer or in the
        backdrop; None if there is none."""
        found = self.plotter.actors.get(name)
        if found is None and self.backdrop is not None:
            found = self.backdrop.named.get(name)
        return found

    @property
    def _window_by_time(self) -> bool:
        """Coloured by time in a moving window: the colours span the window's last ``trail_s`` seconds."""
        return self.options.colour == "time" and self.options.trail_s is not None

    def _build_scene(self) -> None:
        import pyvista as pv

        pl, o = self.plotter, self.options
        #: the still gradient and shell, drawn once and copied into each frame (viz.backdrop); None with --lean
        self.backdrop = None
        if o.lean:
            pl.set_background(scene.BACKGROUND_TOP)
        else:
            self.backdrop = Backdrop(pl)
            self.backdrop.set_gradient(colour.hex_rgb(scene.BACKGROUND_BOTTOM), colour.hex_rgb(scene.BACKGROUND_TOP))
        points = [name for b in self.rig.bodies for name in b.points]
        many = len(points) > 1
        window = o.trail_s
        self._lut = pv.LookupTable(cmap=scene.RIBBON_CMAP if not many else "Greys")
        self._lut.scalar_range = (0.0, 1.0)
        base = colour.cmap_table(scene.RIBBON_CMAP if not many else "Greys")
        self.painters: dict[str, colour.Painter] = {}
        for k, name in enumerate(points):
            if o.colour == "point":
                table = colour.point_colour(k)[None]
            elif many:
                table = colour.ramp_table(colour.point_colour(k))
            else:
                table = base
            self.painters[name] = colour.Painter(table, window_s=window)
        self.path_painter = colour.Painter(colour.hex_rgb(PATH_COLOUR)[None], window_s=window)
        self.rig_scene = RigScene(pl, self.rig, self._trail_style(), o.recent_capacity, o.frozen_budget,
                                  width=o.width, tube=o.tube, tube_radius=o.tube_radius, lean=o.lean,
                                  paint=self.painters, path_paint=self.path_painter, labels=o.labels,
                                  paths=o.paths, still=o.still)
        # --lean: the world's axes drawn in the scene instead of the corner marker (when there are labels to name them)
        world_axes_drawn = self.rig_scene.add_surroundings(shell=not o.lean, world_axes=o.lean)
        self._title = _text(pl, o.title, 14, "title")
        self._hud = _text(pl, "", 10, "hud", courier=True, backdrop=True)
        self._help = _text(pl, "", 10, "help", courier=True, backdrop=True)
        self._say = _text(pl, "", 11, "message")
        self._axes = None
        if not world_axes_drawn:
            self._axes = pl.add_axes(color=scene.TEXT_COLOUR, labels_off=False, line_width=2,
                                     viewport=AXES_VIEWPORT)
            if self.backdrop is not None:
                self.backdrop.add_marker(pl.renderer.axes_widget)
        pl.camera.view_angle = 30.0
        pl.camera_position = self._fixed_camera(fit=self.rig_scene.pointers and not self.rig_scene.pointer)
        self._bar = None
        if o.colour != "point":
            bar_lut = self._lut
            if self._window_by_time:
                # The bar shows the window's times to now, fixed (-trail_s to 0 s): a bar whose range moves is
                # rasterised again (labels, title, colours) each time the window moves on, ~3 ms of a frame on a
                # software renderer ten times a second, and a clock ticking on it besides.
                bar_lut = pv.LookupTable(cmap=self._lut.cmap)
                bar_lut.scalar_range = (-o.trail_s, 0.0)
            self._bar = _scalar_bar(pl, bar_lut, self._bar_title())
            if self._window_by_time:
                n_labels, fmt = bar_labels(o.trail_s)
                self._bar.SetNumberOfLabels(n_labels)
                self._bar.SetLabelFormat(fmt)
        if self.backdrop is not None:
            # what stays as it is while the camera does (the bar of a still range, the title): into the backdrop
            for name in ("reach_shell", "reach_grid", "floor_grid"):
                if name in pl.actors:
                    self.backdrop.add(pl.actors[name], name)
            for still in (self._title, self._bar):
                if still is not None:
                    self.backdrop.add(still)
        self._legend = None
        if many or "parallel" in o.paths:
            entries = [(self.rig_scene._label_texts().get(f"point:{n}", n), self.rig_scene.point_colours[n])
                       for n in points] if many else []
            if "parallel" in o.paths:
                if not many:
                    table = self.painters[points[0]].table          # one row in point mode, a map otherwise
                    entries.append(("body frame ribbon", table[len(table) // 2]))
                entries.append(("path, parallel transport", colour.hex_rgb(PATH_COLOUR)))
            self._legend = _Legend(pl, entries)
        self._layout(force=True)

    def _bar_title(self) -> str:
        """The colour bar's title, in lines short enough to stay inside the window above the bar."""
        o = self.options
        title = f"{o.error_label} (deg)" if o.colour == "error" else COLOUR_MODES[o.colour]
        if self._window_by_time:
            return title + "\n0 = now" + ("\n(dark = high)" if self.many_points else "")
        words = title.split()
        if len(title) > 16 and len(words) > 1:          # "inclination error (deg)" -> two lines
            cut = max(1, len(words) - 1) if len(words) <= 2 else len(words) // 2 + (len(words) % 2)
            title = " ".join(words[:cut]) + "\n" + " ".join(words[cut:])
        return title + ("\n(dark = high)" if self.many_points and o.colour != "point" else "")

    def _fixed_camera(self, fit: bool = False):
        """The default camera, from FIXED_CAMERA's side: at the distance that puts the scene's sphere (one
        pointer's, or all of a rig's reach) in the view, or (``fit``, pointers side by side) the nearest that holds
        their row in the window's width and one sphere in its height."""
        c, r = self.rig_scene.centre, self.rig_scene.radius
        eye, focus, up = scene.FIXED_CAMERA
        eye = np.asarray(eye, dtype=np.float64)
        if not fit:
            return [tuple(c + r * eye), tuple(c + r * np.asarray(focus)), up]
        w, h = self.plotter.window_size
        half_v = math.radians(self.plotter.camera.view_angle / 2)
        half_h = math.atan(math.tan(half_v) * w / h)
        reach = self.rig_scene.reach
        distance = max(1.15 * r / math.tan(half_h), 1.2 * reach / math.tan(half_v))
        return [tuple(c + distance * eye / np.linalg.norm(eye)), tuple(c), up]

    def _trail_style(self) -> dict:
        # smooth_shading=False: pyvista's smooth shading recomputes the normals (a Python filter on every change of
        # the mesh, each frame); the trails carry their own (RigScene shades them Gouraud with those)
        return dict(scalars="rgb", rgb=True, smooth_shading=False, ambient=0.7, diffuse=0.45, specular=0.15,
                    specular_power=25, show_scalar_bar=False)

    def _layout(self, force: bool = False) -> None:
        """Place the text for the window's size: font sizes follow its height; the HUD goes under the title when
        the two would meet; the colour bar and the legend keep clear of the HUD."""
        size = tuple(int(v) for v in self.plotter.window_size)
        if not force and size == self._layout_size:
            return
        self._layout_size = size
        w, h = size
        small = min(w / 1024.0, h / 768.0)
        title_fs = int(np.clip(round(16 * small ** 0.6), 10, 16))      # text shrinks slower than the window
        hud_fs = int(np.clip(round(11 * small ** 0.6), 8, 11))
        for actor, fs in ((self._title, title_fs), (self._hud, hud_fs), (self._help, hud_fs),
                          (self._say, hud_fs + 1)):
            actor.GetTextProperty().SetFontSize(fs)
        self._hud_fs = hud_fs
        if self.rig_scene.labels is not None:
            self.rig_scene.labels.set_font_size(int(np.clip(round(13 * small), 8, 13)))
        if self._bar is not None:
            self._bar.GetTitleTextProperty().SetFontSize(int(np.clip(round(14 * small ** 0.6), 9, 14)))
            self._bar.GetLabelTextProperty().SetFontSize(int(np.clip(round(12 * small ** 0.6), 8, 12)))
        if self._legend is not None:
            self._legend.place(w, h, hud_fs, bottom=int(self.bottom_band * h))
        self._place_text()

    def _place_text(self) -> None:
        """Title top left, HUD top right (under the title if they overlap), help and messages bottom left. The HUD
        is fitted inside the window, above the help (where they share columns) and the legend: its font shrinks to
        :data:`HUD_MIN_FONT`, then its long lines are cut in the middle and its sensor lines cut short (the time
        lines kept), saying so."""
        w, h = (int(v) for v in self.plotter.window_size)
        margin = max(4, int(0.008 * w))
        renderer = self.plotter.renderer
        if self._title_fitted != (w, h, self.options.title):   # (a text set again is drawn again: only on a change)
            self._title_fitted = (w, h, self.options.title)
            self._title.SetInput(self.options.title)
            tw, _ = _extent(self._title, renderer)
            if tw > w - 2 * margin:                  # a long title loses its middle, not its end
                chars = max(8, int(len(self.options.title) * (w - 2 * margin) / tw))
                self._title.SetInput(fit_lines([self.options.title], chars, 1, 0)[0])
        tw, th = _extent(self._title, renderer)
        self._title.SetPosition(margin, h - margin - th)
        bottom = margin + int(self.bottom_band * h)
        self._help.SetPosition(margin, bottom)
        help_w, help_h = _extent(self._help, renderer)
        self._say.SetPosition(margin, bottom + help_h + (margin if help_h else 0))
        say_w, say_h = _extent(self._say, renderer)
        left_w, left_top = max(help_w, say_w), bottom + help_h + say_h + (2 * margin if say_h else margin)
        legend_top = self._legend.top if self._legend is not None else 0
        hw, hh, top = self._fit_hud(w, h, margin, tw, th, left_w, left_top, legend_top)
        self._hud.SetPosition(max(margin, w - margin - hw), top - hh)
        hud_bottom = (top - hh) / h
        widget = getattr(renderer, "axes_widget", None)
        if self._axes is not None and widget is not None:
            x0, y0, x1, y1 = AXES_VIEWPORT
            if w - margin - hw < x1 * w and hud_bottom < y1:      # the HUD reaches over the corner: go under it
                y1 = max(y1 - y0, hud_bottom - 0.01)
                y0 = y1 - (AXES_VIEWPORT[3] - AXES_VIEWPORT[1])
            widget.SetViewport(x0, y0, x1, y1)
        if self._bar is not None:
            bar_top = min(0.62, hud_bottom - 0.08)
            self._bar.SetPosition(0.885, 0.12)
            self._bar.SetPosition2(0.06, max(0.15, bar_top - 0.12))

    def _fit_hud(self, w: int, h: int, margin: int, tw: int, th: int, left_w: int, left_top: int,
                 legend_top: int) -> tuple[int, int, int]:
        """Set the HUD's font and text so that it fits the window (see :meth:`_place_text`); returns its extent
        and the y of its top edge (px)."""
        renderer, prop = self.plotter.renderer, self._hud.GetTextProperty()
        full = self._hud_full or self._hud.GetInput() or ""
        if self._hud.GetInput() != full:
            self._hud.SetInput(full)
        hw = hh = top = 0
        for fs in range(self._hud_fs, min(self._hud_fs, HUD_MIN_FONT) - 1, -1):
            prop.SetFontSize(fs)
            hw, hh = _extent(self._hud, renderer)
            top, floor = self._hud_room(w, h, margin, tw, th, hw, left_w, left_top, legend_top)
            if hw <= w - 2 * margin and hh <= top - floor:
                return hw, hh, top
        lines = full.splitlines()
        if not lines:
            return hw, hh, top
        char_w = hw / max(len(line) for line in lines)      # a monospaced font: every glyph as wide
        line_h = hh / len(lines)
        max_chars = max(12, int((w - 2 * margin) / char_w))
        top, floor = self._hud_room(w, h, margin, tw, th, min(hw, w - 2 * margin), left_w, left_top, legend_top)
        max_lines = max(2, int((top - floor) / line_h))
        self._hud.SetInput("\n".join(fit_lines(lines, max_chars, max_lines, self._hud_head)))
        hw, hh = _extent(self._hud, renderer)
        return hw, hh, top

    @staticmethod
    def _hud_room(w: int, h: int, margin: int, tw: int, th: int, hw: int, left_w: int, left_top: int,
                  legend_top: int) -> tuple[int, int]:
        """(top, floor) in px between which a HUD ``hw`` px wide goes: under the title when they would meet, above
        the legend (always in its column) and above the help and messages when they share columns."""
        below = tw + hw + 3 * margin > w
        top = h - margin - (th + margin if below else 0)
        floor = max(margin, legend_top + margin if legend_top else 0,
                    left_top if left_w and left_w + hw + 3 * margin > w else 0)
        return top, floor

    # ----------------------------------------------------------------- update
    def step(self) -> int:
        """Take the next pose frame from ``frames`` and draw it (not render). Returns how many poses it held."""
        frame = self.frames_source()
        self.draw(frame)
        return len(frame)

    def draw(self, frame: PoseFrame) -> None:
        """Append a frame's poses to the trails (only those within the time window), move the bodies, refresh the
        colours and the HUD (at most every ``hud_interval_s``); a frame that restarts the stream (a seek) clears
        what was drawn first."""
        if frame.restart:
            self.clear()
        if len(frame) or frame.restart:
            self.needs_render = True
        self.status = frame.status
        self.held_poses = frame.held_poses
        self.lead = frame.lead
        self.last_frame = frame
        if len(frame):
            if self._t_zero is None:
                self._t_zero = float(frame.t_s[0])
            self._t_last = float(frame.t_s[-1])
            times = frame.t_s - self._t_zero
            values = {b: self._colour_values(frame, b) for b in frame.poses}
            keep = slice(None)
            if self.options.trail_s is not None:
                first = int(np.searchsorted(times, times[-1] - self.options.trail_s, side="left"))
                keep = slice(first, None)
            self.rig_scene.draw({b: p[keep] for b, p in frame.poses.items()},
                                {n: p[keep] for n, p in frame.points_m.items()},
                                {b: v[keep] for b, v in values.items()}, times[keep])
            for v in values.values():
                if np.isfinite(v).any():
                    self._value_max = max(self._value_max, float(np.nanmax(v)))
            if self.options.trail_s is None and self._update_colour_range():
                self._repaint()
            self._update_camera(frame)
        self.frames_drawn += 1
        now = time.monotonic()
        if self._hud_due:
            self._hud_due = False
            self._update_hud()
            self.needs_render = True
        elif now - self._hud_time >= self.options.hud_interval_s:
            self._hud_time = now
            self.needs_render = True
            if self.options.trail_s is not None and self._t_last is not None:
                # the window moves on now, the HUD's text follows at the next frame: each costs a frame a few ms
                # (the repainted trails; the HUD's text), and one frame paying both was what set the live window's
                # worst latencies
                self._age_trails()
                self._hud_due = True
            else:
                self._update_hud()

    def _age_trails(self) -> None:
        """The time window moves on: cut off what left it, fade the rest by its age (and, by time, colour the
        window)."""
        now = self._t_last - self._t_zero
        for p in (*self.painters.values(), self.path_painter):
            p.now = now
        for s in self.rig_scene.all_sweeps():
            s.trim_before(now - self.options.trail_s)
        self._update_colour_range(exact=True)
        self._repaint()

    def _repaint(self) -> None:
        for s in self.rig_scene.all_sweeps():
            s.repaint()

    def _colour_values(self, frame: PoseFrame, body: str) -> np.ndarray:
        """Colour scalars of a body's new poses: time (s from the first pose), |ω| (deg/s) or the error against the
        reference (deg, NaN where it has none); the time again for colours by point (fading uses it)."""
        mode = self.options.colour
        if mode == "speed":
            return np.degrees(frame.speed_rad_s[body])
        if mode == "error":
            return np.degrees(frame.error_rad[body])
        return frame.t_s - self._t_zero

    def _colour_range(self, exact: bool) -> tuple[float, float] | None:
        o = self.options
        if o.colour == "speed":
            return 0.0, o.speed_range_dps
        if o.colour == "time" and o.trail_s is not None and self._t_last is not None:
            now = self._t_last - self._t_zero
            lo = max(0.0, now - o.trail_s)
            return lo, max(now, lo + 1e-3)
        hi = max(self._value_max, 1e-3)
        if not exact:
            if hi <= self._lut.scalar_range[1]:
                return None
            hi = round_ceiling(hi)
        return 0.0, max(hi, 1e-3)

    def _update_colour_range(self, exact: bool = False) -> bool:
        """Fit the colour map to the values drawn; True when it changed (the trails must be painted again). A
        change re-paints every drawn vertex and re-rasterises the colour bar's labels, so while streaming the range
        grows through round values (1, 2, 5 × 10^k, labelled at round steps): a handful of changes per decade of
        time instead of one every few frames. ``exact`` (stills, and the moving window) fits it tightly."""
        rng = self._colour_range(exact)
        if rng is None or tuple(self._lut.scalar_range) == rng:
            return False
        self._lut.scalar_range = rng
        for p in self.painters.values():
            p.lo, p.hi = rng
        if self._bar is not None and not self._window_by_time:
            if rng[0] == 0.0:
                n_labels, fmt = bar_labels(rng[1])
            else:
                n_labels, fmt = 5, "%.1f" if rng[1] - rng[0] < 10 else "%.0f"
            self._bar.SetNumberOfLabels(n_labels)
            self._bar.SetLabelFormat(fmt)
            if self.backdrop is not None:
                self.backdrop.invalidate()             # (the bar's own time does not follow its colour map's)
        return True

    def _update_camera(self, frame: PoseFrame) -> None:
        if not self.options.follow:
            return
        if self.rig_scene.pointer:
            tip = next(iter(frame.points_m.values()))[-1] / self.rig_scene.reach      # the pointer pivots at 0
            direction = tip + np.array([0.0, 0.0, 0.7])
            direction /= np.linalg.norm(direction)
            r = self.rig_scene.reach
            self.plotter.camera_position = [tuple(4.4 * r * direction), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)]
            return
        # A rig: keep the camera's direction and distance (the user may have turned it), move it with the rig.
        focus = np.mean([m[:3, 3] for m in self.rig_scene.newest.values()], axis=0)
        cam = self.plotter.camera
        shift = focus - np.asarray(cam.focal_point)
        cam.focal_point = tuple(focus)
        cam.position = tuple(np.asarray(cam.position) + shift)

    def aim_camera(self, distance: float = 4.7) -> None:
        """Fixed camera for a picture, from the side where the trails are (world z up): a pointer seen around its
        sphere, a rig framed to what it drew."""
        if not self.rig_scene.pointers:
            self._frame_drawing()
            return
        if not self.rig_scene.pointer:          # pointers side by side: the fixed view, near enough to fill it
            self.plotter.camera_position = self._fixed_camera(fit=True)
            return
        origin, scale = self.rig_scene.centre, self.rig_scene.radius
        centre = (self._trail_centre(origin) - origin) / scale
        horizontal = np.array([centre[0], centre[1], 0.0])
        if np.linalg.norm(horizontal) < 0.15:
            eye = np.asarray(scene.FIXED_CAMERA[0]) / np.linalg.norm(scene.FIXED_CAMERA[0])
            self.plotter.camera_position = [tuple(origin + scale * distance * eye), tuple(origin), (0.0, 0.0, 1.0)]
            return
        horizontal /= np.linalg.norm(horizontal)
        self.plotter.camera_position = [tuple(origin + scale * distance * _side_view(horizontal, centre[2])),
                                        tuple(origin), (0.0, 0.0, 1.0)]

    def _trail_centre(self, default: np.ndarray) -> np.ndarray:
        """Where the trails spend their time (m): the mean of their rings' centres, each weighted by the time until
        the next ring, so a still stretch that the decimation drew with a few rings counts for as long as it lasted
        (``default`` when nothing is drawn)."""
        weighted, total = np.zeros(3), 0.0
        for sweep in self.rig_scene.all_sweeps():
            centres, times = sweep.ring_centres_and_times()
            w = np.clip(np.diff(times, append=times[-1:]), 0.0, None)
            if len(w) and w.sum() <= 0.0:              # one ring, or all at one time: each counts alike
                w = np.ones(len(w))
            weighted += w @ centres
            total += float(w.sum())
        return weighted / total if total > 0.0 else np.asarray(default, dtype=np.float64)

    def _frame_drawing(self) -> None:
        """A rig: look at the box around the trails and the bodies, from the side the trails lean to, close enough
        that it fills the view."""
        pts = [self.rig_scene.vertices().astype(np.float64)]
        pts += [np.array([m[:3, 3] for m in self.rig_scene.newest.values()]).reshape(-1, 3)]
        pts = np.vstack([p for p in pts if len(p)] or [self.rig_scene.centre[None]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = 0.5 * (lo + hi)
        radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.2 * self.rig_scene.reach)
        root = self.rig_scene.centre
        lean = (self._trail_centre(pts.mean(axis=0)) - root) / self.rig_scene.radius
        horizontal = np.array([lean[0], lean[1], 0.0])
        if np.linalg.norm(horizontal) < 0.15:
            horizontal = np.asarray(scene.FIXED_CAMERA[0][:2] + (0.0,))
        direction = _side_view(horizontal / np.linalg.norm(horizontal), 0.0)
        distance = 1.15 * radius / math.sin(math.radians(self.plotter.camera.view_angle / 2))
        self.plotter.camera_position = [tuple(centre + distance * direction), tuple(centre), (0.0, 0.0, 1.0)]

    # ------------------------------------------------------------------ keys
    def toggle_follow(self) -> str:
        self.options.follow = not self.options.follow
        self.needs_render = True
        if not self.options.follow:
            self.plotter.camera_position = self._fixed_camera(fit=self.rig_scene.pointers and not self.rig_scene.pointer)
        return "camera follows the body" if self.options.follow else "camera fixed"

    def toggle_help(self) -> None:
        self.options.show_help = not self.options.show_help
        self._show_help()

    def set_help(self, text: str) -> None:
        """The keys, for ``h`` (the corner then says ``h: help``)."""
        self.help_text = text
        self._show_help()

    def _show_help(self) -> None:
        shown = self.help_text if self.options.show_help else (HELP_TEXT if self.help_text else "")
        self._help.SetInput(shown)
        self._place_text()
        self.needs_render = True

    def say(self, text: str) -> None:
        """Show a short answer (a key's) above the help for :data:`viz.keys.MESSAGE_S` seconds."""
        self._messages = [(text, time.monotonic() + MESSAGE_S)]
        self._say.SetInput(text)
        self._place_text()
        self.needs_render = True

    def request_quit(self) -> None:
        self.quit_requested = True

    def tare(self, stream, heading_only: bool = False) -> str:
        """The stream's tare (``RigStream.tare``); the trails start again from the tared pose."""
        done = stream.tare(heading_only)
        if not done:
            return "tare: nothing posed yet"
        self.clear()
        return "tare: heading of every body to its rig pose" if heading_only else "tare: every body to its rig pose"

    def clear(self) -> None:
        """Forget every trail (a restarted stream): the next poses start a new drawing."""
        self.rig_scene.clear()
        self.needs_render = True
        self._t_zero = self._t_last = None
        self._value_max = 1e-3
        self._update_colour_range(exact=True)       # the map starts again with the drawing (it only grows)

    # -------------------------------------------------------------------- HUD
    def hud_text(self) -> str:
        """The HUD as text (also what the window shows, top right): one block per sensor (one line each for more
        than :data:`HUD_BLOCKS_UP_TO` sensors), then the time."""
        compact = self._layout_size is not None and self._layout_size[0] < 700
        lines = self._sensor_lines(compact) if len(self.status) > HUD_BLOCKS_UP_TO else self._sensor_blocks(compact)
        self._hud_head = len(lines)         # the sensors' lines; what follows is kept whole when the HUD is cut
        if self.held_poses:
            lines.append(f"poses with a sensor held: {self.held_poses}")
        if self.lead and self.lead != self.rig.sensors[0]:
            lines.append(f"posed at {self.lead}'s sample times: {self.rig.sensors[0]} was silent")
        pb = self.playback
        if self._t_last is not None and self._t_zero is not None:
            clock = ""
            if self.movie_speed is not None:
                clock = f"  x{self.movie_speed:g}"
            elif pb is not None:
                clock = "  paused" if pb.clock.paused else f"  x{pb.clock.speed:g}"
            window = f"  (last {self.options.trail_s:g} s)" if self.options.trail_s is not None else ""
            origin = self._t_zero if self.options.time_origin_s is None else self.options.time_origin_s
            lines.append(f"t = {self._t_last - origin:8.2f} s{clock}{window}")
        if pb is not None:
            lines.append(f"replay {pb.position_s:7.1f} / {pb.duration_s:.1f} s")
        if self.status_line is not None:
            extra = self.status_line()
            if extra:
                lines.append(extra)
        return "\n".join(lines)

    @staticmethod
    def _sensor_name(st: SensorStatus) -> str:
        port = st.source.port.strip("/")
        return st.sensor_id if not port or port.rsplit("/", 1)[-1] == st.sensor_id else f"{st.sensor_id} ({port})"

    @property
    def _calibrated(self) -> bool:
        """Whether any sensor shown is calibrated (the HUD then says per sensor what corrects it, ``uncalibrated``
        included; a rig without ``[sensor.ID]`` tables shows what it always did)."""
        return any(st.calibration != "uncalibrated" for st in self.status)

    def _sensor_lines(self, compact: bool) -> list[str]:
        """A rig of many sensors: the estimator once, then one line per sensor with its rate and samples and only
        what is wrong (gaps, late samples, invalid samples, checksum errors, skipped bytes, queue drops,
        reconnects, a bias still searching, DISCONNECTED, the newest error), so that 16 sensors take 17 lines, not
        48."""
        methods = sorted({st.estimator for st in self.status})
        lines = [f"{len(self.status)} sensors: {methods[0] if len(methods) == 1 else ', '.join(methods)}"]
        names = [self._sensor_name(st) + ":" for st in self.status]
        width = max(len(name) for name in names)
        for name, st in zip(names, self.status):
            notes = [f"{label} {n}" for label, n in (("gaps", st.gaps), ("late", st.dropped - st.invalid),
                                                      ("invalid", st.invalid),
                                                      ("checksum errors", st.source.checksum_errors),
                                                      ("queue dropped", st.source.queue_dropped),
                                                      ("reconnects", st.source.reconnects)) if n]
            if st.source.bytes_skipped:
                notes.append(f"skipped {st.source.bytes_skipped} B")
            if st.bias == SEARCHING:
                notes.append("bias: searching for rest")
            if not st.source.connected:
                notes.append("DISCONNECTED")
            if math.isfinite(st.error_deg):
                notes.append(f"{self.options.error_label} {st.error_deg:.2f} deg")
            if st.source.last_error:
                notes.append(st.source.last_error[:40 if compact else 60])
            if st.heading:          # the joint that holds its heading, how well the motion rates it, its 1σ
                kind, _, rest = st.heading.partition(" to ")       # the parent is the rig's: not repeated here
                notes.append(f"{kind} heading {rest.partition(' ')[2]}".rstrip())
            cal = f"  {st.calibration}" if self._calibrated else ""     # once any sensor of the rig is calibrated
            lines.append(f"{name:<{width}} {st.rate_hz:6.1f} Hz {st.samples:>7}{cal}" +
                         (f"  {', '.join(notes)}" if notes else "  ok"))
        return lines

    def _sensor_blocks(self, compact: bool) -> list[str]:
        """One block of lines per sensor: rate and samples, estimator and bias, the port's health."""
        lines = []
        for st in self.status:
            name = self._sensor_name(st)
            lines.append(f"{name}: {st.rate_hz:7.1f} Hz  {st.samples} samples")
            if self._calibrated:       # what corrects it, once any sensor of the rig is calibrated
                lines.append(f"  {st.calibration}")
            if compact:
                lines.append(f"  {st.estimator.split(',')[0]}, bias {st.bias.split(' [')[0]}")
                lines.append(f"  gaps {st.gaps}  late {st.dropped - st.invalid}  "
                             f"checksum errors {st.source.checksum_errors}"
                             + (f"  invalid {st.invalid}" if st.invalid else ""))
            else:
                lines.append(f"  {st.estimator}, bias {st.bias}")
                lines.append(f"  gaps {st.gaps}  late/dropped {st.dropped - st.invalid}  checksum errors "
                             f"{st.source.checksum_errors}  skipped {st.source.bytes_skipped} B"
                             + (f"  invalid {st.invalid}" if st.invalid else ""))
            if st.heading:
                lines.append(f"  heading held by its {st.heading}")
            if st.source.queue_dropped or st.source.reconnects:
                lines.append(f"  queue dropped {st.source.queue_dropped}  reconnects {st.source.reconnects}")
            if not st.source.connected:
                lines.append("  DISCONNECTED")
            if math.isfinite(st.error_deg):
                lines.append(f"  {self.options.error_label} {st.error_deg:6.2f} deg")
            if st.source.last_error:
                lines.append(f"  {st.source.last_error[:40 if compact else 60]}")
        return lines

    def _update_hud(self) -> None:
        self._layout()
        self._hud_full = self.hud_text()
        self._hud.SetInput(self._hud_full)
        if self._messages and time.monotonic() > self._messages[0][1]:
            self._messages = []
            self._say.SetInput("")
        self._place_text()

    # -------------------------------------------------------------- offscreen
    def render(self) -> None:
        """Draw a frame now (offscreen too: pyvista's ``render()`` does nothing before ``show()``, and its
        ``screenshot()`` renders only the first time)."""
        self.plotter.render_window.Render()

    def _finish_picture(self) -> None:
        """Bring a picture up to date: the window cut and faded to the newest pose, the colours fitted."""
        if self.options.trail_s is not None and self._t_last is not None:
            self._age_trails()
        elif self._update_colour_range(exact=True):
            self._repaint()
        self._update_hud()

    def image(self) -> np.ndarray:
        """Render and return the frame as an (H, W, 3) uint8 array (the HUD brought up to date first)."""
        self._finish_picture()
        self.render()
        return np.asarray(self.plotter.screenshot(None, return_img=True))

    def save_screenshot(self, path: str | Path) -> None:
        """Render and write a PNG (the HUD and the colour map brought up to date first)."""
        self._finish_picture()
        self.render()
        self.plotter.screenshot(str(path))


def fit_lines(lines: list[str], max_chars: int, max_lines: int, head: int) -> list[str]:
    """``lines`` cut to at most ``max_lines`` lines of at most ``max_chars`` characters: a long line loses its middle
    (``...``: a path keeps its start and its file name), and when there are too many lines the first ``head`` (the
    sensors') are cut short with a line saying how many are not shown; the lines after them (the times) stay."""
    def cut(line: str) -> str:
        if len(line) <= max_chars:
            return line
        keep = max_chars - 3
        return line[:keep - keep * 2 // 5] + "..." + line[len(line) - keep * 2 // 5:]

    tail = lines[head:]
    if len(lines) > max_lines:
        shown = max(0, max_lines - len(tail) - 1)
        hidden = head - shown
        note = [f"... {hidden} more line{'s' if hidden > 1 else ''}: a larger window shows them"] if hidden > 0 else []
        lines = (lines[:shown] + note + tail)[-max_lines:]
    return [cut(line) for line in lines]


def _side_view(horizontal: np.ndarray, height: float) -> np.ndarray:
    """A unit view direction 35° to the side of ``horizontal`` (unit, z = 0) and above it by ``height`` (clipped)
    + 0.55 rad, so the trail sits off-centre on the near side."""
    side = np.cross([0.0, 0.0, 1.0], horizontal)
    direction = np.cos(np.radians(35)) * horizontal + np.sin(np.radians(35)) * side
    elevation = np.clip(height, -0.6, 0.6) + 0.55
    return direction * np.cos(elevation) + np.array([0.0, 0.0, np.sin(elevation)])


def _text(plotter, text: str, font_size: int, name: str, courier: bool = False, backdrop: bool = False):
    """A 2D text actor placed in pixels (the view lays it out), in the scene's text colour; ``backdrop``: on a
    translucent patch of the background's colour, legible where a small window puts it over the scene."""
    import vtk

    actor = vtk.vtkTextActor()
    actor.SetInput(text)
    prop = actor.GetTextProperty()
    prop.SetFontSize(font_size)
    prop.SetColor(*colour.hex_rgb(scene.TEXT_COLOUR))
    if backdrop:
        prop.SetBackgroundColor(*colour.hex_rgb(scene.BACKGROUND_TOP))
        prop.SetBackgroundOpacity(0.7)
    if courier:
        prop.SetFontFamilyToCourier()
    actor.GetPositionCoordinate().SetCoordinateSystemToDisplay()
    plotter.renderer.AddViewProp(actor)
    return actor


def _extent(actor, renderer) -> tuple[int, int]:
    """(width, height) in pixels of a text actor as it will be drawn ((0, 0) when empty)."""
    if not actor.GetInput():
        return 0, 0
    size = [0.0, 0.0]
    actor.GetSize(renderer, size)
    return int(math.ceil(size[0])), int(math.ceil(size[1]))


def _scalar_bar(plotter, lut, title: str):
    """A vertical colour bar of ``lut`` at the right (placed by the view's layout)."""
    import vtk

    bar = vtk.vtkScalarBarActor()
    bar.SetLookupTable(lut)
    bar.SetTitle(title)
    bar.SetNumberOfLabels(5)
    bar.SetLabelFormat("%.0f")
    bar.SetOrientationToVertical()
    bar.SetBarRatio(0.3)
    bar.GetPositionCoordinate().SetCoordinateSystemToNormalizedViewport()
    rgb = colour.hex_rgb(scene.TEXT_COLOUR)
    for prop in (bar.GetTitleTextProperty(), bar.GetLabelTextProperty()):
        prop.SetColor(*rgb)
        prop.SetShadow(False)
        prop.SetItalic(False)
        prop.SetBold(False)
    bar.GetTitleTextProperty().SetFontSize(14)
    bar.GetLabelTextProperty().SetFontSize(12)
    bar.SetUnconstrainedFontSize(True)
    plotter.renderer.AddViewProp(bar)
    return bar


class _Legend:
    """Which colour is which traced point: a swatch and a name a line (in the text colour: legible whatever the
    point's colour), at the lower right, on a translucent white patch. Drawn as two props: one text actor holding
    every name (a line each) and one 2D polygon set (the patch and the swatches, coloured per cell). Why not
    ``vtkLegendBoxActor``: it draws each entry as props of its own, ~2.4 ms of a software-rendered frame at 8
    entries (of ~18: the 8-pointer live window, measured toggling it)."""

    def __init__(self, plotter, entries: list[tuple[str, np.ndarray]]) -> None:
        import vtk
        from vtk.util.numpy_support import numpy_to_vtk

        self.renderer = plotter.renderer
        self.n = len(entries)
        self.names = vtk.vtkTextActor()
        self.names.SetInput("\n".join(name for name, _ in entries))
        prop = self.names.GetTextProperty()
        prop.SetColor(*colour.hex_rgb(scene.TEXT_COLOUR))
        prop.SetShadow(False)
        prop.SetLineSpacing(1.25)
        prop.SetJustificationToLeft()
        prop.SetVerticalJustificationToTop()
        self.names.GetPositionCoordinate().SetCoordinateSystemToDisplay()
        # cells: the patch, then one square per entry; RGBA per cell (the patch white at 60 %)
        self._points = vtk.vtkPoints()
        self._points.SetNumberOfPoints(4 * (self.n + 1))
        polys = vtk.vtkCellArray()
        for k in range(self.n + 1):
            polys.InsertNextCell(4, [4 * k, 4 * k + 1, 4 * k + 2, 4 * k + 3])
        rgba = np.full((self.n + 1, 4), 255, dtype=np.uint8)
        rgba[0, 3] = 153
        if entries:
            rgba[1:, :3] = np.clip(np.array([rgb for _, rgb in entries], dtype=float) * 255 + 0.5, 0, 255)
        poly = vtk.vtkPolyData()
        poly.SetPoints(self._points)
        poly.SetPolys(polys)
        poly.GetCellData().SetScalars(numpy_to_vtk(rgba, deep=True, array_type=vtk.VTK_UNSIGNED_CHAR))
        mapper = vtk.vtkPolyDataMapper2D()
        mapper.SetInputData(poly)
        mapper.SetColorModeToDirectScalars()
        mapper.SetScalarModeToUseCellData()
        self.swatches = vtk.vtkActor2D()
        self.swatches.SetMapper(mapper)
        self.top = 0
        self.box = (0, 0, 0, 0)                 # x, y, width, height of the patch (px)
        plotter.renderer.AddViewProp(self.swatches)
        plotter.renderer.AddViewProp(self.names)

    def place(self, w: int, h: int, font_size: int, bottom: int = 0) -> None:
        """Lower right (``bottom`` px up), sized for its entries at ``font_size`` (px)."""
        self.names.GetTextProperty().SetFontSize(int(round(1.3 * font_size)))
        size = [0.0, 0.0]
        self.names.GetSize(self.renderer, size)
        pad = 0.4 * font_size
        swatch = 0.8 * font_size
        width = min(0.45 * w, size[0] + swatch + 3 * pad)
        height = size[1] + 2 * pad
        margin = max(4, int(0.008 * w))
        x0, y0 = w - margin - width, margin + bottom
        self.names.SetPosition(x0 + swatch + 2 * pad, y0 + height - pad)
        pitch = size[1] / max(self.n, 1)                 # each name's line, top down: its swatch at its middle
        corners = [(x0, y0), (x0 + width, y0), (x0 + width, y0 + height), (x0, y0 + height)]
        for k in range(self.n):
            cy = y0 + height - pad - (k + 0.5) * pitch
            cx, half = x0 + pad + 0.5 * swatch, 0.5 * swatch          # a diamond, as the legend box drew them
            corners += [(cx, cy - half), (cx + half, cy), (cx, cy + half), (cx - half, cy)]
        for i, (x, y) in enumerate(corners):
            self._points.SetPoint(i, x, y, 0.0)
        self._points.Modified()
        self.box = (int(x0), int(y0), int(math.ceil(width)), int(math.ceil(height)))
        self.top = int(math.ceil(margin + bottom + height))     # px from the bottom: the HUD keeps above it
