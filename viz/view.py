"""The real-time ribbon view: one loop for live ports and replays.

Once per frame :meth:`RibbonView.step` drains every pending sample from the source (on the GUI thread),
integrates each sensor's new rates, appends only the new rings to its trail (:class:`viz.trail.StreamingSweep`),
moves the body frame and rewrites the HUD; the caller renders. The same view renders offscreen for screenshots,
movies, tests and the benchmark.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from drivers.sample import Sample
from rig import quat
from rig.integrate import DEFAULT_STREAMING_METHOD
from viz import scene
from viz.ribbon import BODY_X, pointer_tip_path, quat_to_matrices, ribbon_profile, tube_profile
from viz.stream import SensorTrack
from viz.trail import StreamingSweep

COLOUR_MODES = {"time": "time (s)", "speed": "speed (deg/s)", "error": "error (deg)"}

HELP_TEXT = ("space  play / pause\n"
             "+ / -  speed x2 / x0.5\n"
             ". / ,  step 0.1 s (paused)\n"
             "right / left  seek +/-5 s\n"
             "home  restart\n"
             "f  follow the body / fixed camera\n"
             "h  this help\n"
             "q  quit")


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
    """What the view draws. ``width`` and ``tube_radius`` in units of the unit pointer (or m with a rig);
    ``method``, ``q0`` (4,), ``bias_rad_s`` (3,, sensor frame; or a dict sensor id -> (3,)) configure each
    sensor's streaming integrator."""

    colour: str = "time"
    width: float = 0.09
    tube: bool = False
    tube_radius: float = 0.03
    follow: bool = False
    recent_capacity: int = 1024     # rings at full resolution (the newest ~1 s at 1 kHz)
    frozen_budget: int = 3000       # decimated rings drawn before the older trail is thinned: keeps a frame flat
    title: str = "imurig"
    show_help: bool = False
    lean: bool = False        # no shaded sphere, no gradient, unlit trail: cheaper frames in software rendering
    hud_interval_s: float = 0.1   # the HUD text is re-rasterised at most this often
    reference: Callable[[np.ndarray], np.ndarray] | None = None   # t (rel. s) -> q_ref_body (N, 4), NaN rows
    speed_range_dps: float = 720.0
    method: str = DEFAULT_STREAMING_METHOD
    q0: np.ndarray | None = None
    bias_rad_s: np.ndarray | None = None
    mount_q_body_sensor: np.ndarray | None = None   # (4,): the body is q_ref_sensor ⊗ q_body_sensor⁻¹
    rig: object = None        # a rig.model.Rig: its points' ribbons and bodies' frames instead of the pointer


@dataclass
class _Body:
    """One sensor in the view: its track, its trail (None when a rig draws the trails) and its actors."""

    track: SensorTrack
    sweep: StreamingSweep | None
    actors: list = field(default_factory=list)
    ribbon_actors: tuple = ()
    tip_actor: object = None
    last_error_deg: float = float("nan")


class RibbonView:
    """The scene and its per-frame update for any source with ``drain()`` and ``status``.

    Parameters
    ----------
    plotter : a ``pyvista.Plotter`` (see :func:`viz.scene.new_plotter`).
    source : the sample source, drained once per :meth:`step`.
    options : :class:`ViewOptions`.
    clock : the replay clock, when the source is a replay (the HUD shows its speed and pause state).
    """

    def __init__(self, plotter, source, options: ViewOptions | None = None, clock=None):
        self.plotter = plotter
        self.source = source
        self.options = options or ViewOptions()
        if self.options.colour not in COLOUR_MODES:
            raise ValueError(f"colour must be one of {', '.join(COLOUR_MODES)}, got {self.options.colour!r}")
        self.clock = clock
        self.bodies: dict[str, _Body] = {}
        self.frames = 0
        self._t_zero: float | None = None
        self._value_max = 1e-3
        self._hud_time = -math.inf
        self._build_scene()

    # ------------------------------------------------------------------ scene
    def _build_scene(self) -> None:
        import pyvista as pv

        pl = self.plotter
        if self.options.lean:
            pl.set_background(scene.BACKGROUND_TOP)
        else:
            pl.set_background(scene.BACKGROUND_BOTTOM, top=scene.BACKGROUND_TOP)
        self._lut = pv.LookupTable(cmap=scene.RIBBON_CMAP)
        self._lut.scalar_range = (0.0, 1.0)
        self.rig_scene = None
        if self.options.rig is not None:
            from viz.rig_scene import RigScene

            o = self.options
            self.rig_scene = RigScene(pl, o.rig, self._lut, self._trail_style(), o.recent_capacity, o.frozen_budget)
            scene.add_reach(pl, radius=self.rig_scene.radius, shell=not o.lean, centre=self.rig_scene.centre)
        else:
            scene.add_reach(pl, shell=not self.options.lean)
        self._title = pl.add_text(self.options.title, position="upper_left", font_size=12,
                                  color=scene.TEXT_COLOUR, name="title")
        self._hud = pl.add_text("", position="upper_right", font_size=9, color=scene.TEXT_COLOUR, name="hud",
                                font="courier")
        self._help = pl.add_text(HELP_TEXT if self.options.show_help else "h: help", position="lower_left",
                                 font_size=9, color=scene.TEXT_COLOUR, name="help", font="courier")
        pl.add_axes(color=scene.TEXT_COLOUR, labels_off=False, line_width=2, viewport=(0.0, 0.74, 0.13, 0.92))
        pl.camera_position = scene.FIXED_CAMERA
        pl.camera.view_angle = 30.0
        self._bar_added = False
        self._bar = None

    def _new_track(self, sensor_id: str) -> SensorTrack:
        o = self.options
        bias = o.bias_rad_s.get(sensor_id) if isinstance(o.bias_rad_s, dict) else o.bias_rad_s
        return SensorTrack(sensor_id, method=o.method, q0=o.q0, bias_rad_s=bias)

    def add_sensor(self, sensor_id: str) -> None:
        """Create a sensor's trail and frame before its first sample (else that happens at the first sample, and the
        first render of new actors compiles their shaders, and the integrator's kernels compile: slow once)."""
        from rig.integrate import warm_up

        warm_up()
        self._body(sensor_id)

    def _trail_style(self) -> dict:
        return dict(scalars="value", cmap=scene.RIBBON_CMAP, smooth_shading=True, ambient=0.7, diffuse=0.45,
                    specular=0.15, specular_power=25, show_scalar_bar=False)

    def _body(self, sensor_id: str) -> _Body:
        body = self.bodies.get(sensor_id)
        if body is not None:
            return body
        import pyvista as pv

        o = self.options
        if self.rig_scene is not None:           # the rig draws the trails and frames; the sensor has a track
            body = _Body(self._new_track(sensor_id), None)
            body.ribbon_actors = tuple(self.rig_scene.actors)
            self.bodies[sensor_id] = body
            self._add_bar(self.rig_scene.actors[-1])
            return body
        if o.tube:
            profile = tube_profile(o.tube_radius, sides=10)
            sweep = StreamingSweep(profile, closed=True, normals_profile=profile / o.tube_radius,
                                   recent_capacity=o.recent_capacity, frozen_budget=o.frozen_budget)
        else:
            sweep = StreamingSweep(ribbon_profile(o.width), recent_capacity=o.recent_capacity,
                                   frozen_budget=o.frozen_budget)
        body = _Body(self._new_track(sensor_id), sweep)
        style = self._trail_style()
        a1 = self.plotter.add_mesh(sweep.frozen, name=f"frozen_{sensor_id}", **style)
        a2 = self.plotter.add_mesh(sweep.recent, name=f"recent_{sensor_id}", **style)
        for a in (a1, a2):
            a.mapper.lookup_table = self._lut
            a.mapper.scalar_range = self._lut.scalar_range
            a.prop.backface_culling = False
            if o.lean:
                a.prop.lighting = False
        body.ribbon_actors = (a1, a2)
        for mesh, colour in scene.body_frame_meshes():
            body.actors.append(self.plotter.add_mesh(mesh, color=colour, ambient=0.3, specular=0.4,
                                                     name=f"axis_{sensor_id}_{len(body.actors)}"))
        body.tip_actor = self.plotter.add_mesh(pv.Sphere(radius=0.035), color="#111111", specular=0.5,
                                               name=f"tip_{sensor_id}")
        self._add_bar(a2)
        self.bodies[sensor_id] = body
        return body

    def _add_bar(self, actor) -> None:
        if not self._bar_added:
            self._bar = self.plotter.add_scalar_bar(
                COLOUR_MODES[self.options.colour], mapper=actor.mapper, color=scene.TEXT_COLOUR, vertical=True,
                position_x=0.89, position_y=0.12, width=0.05, height=0.5, n_labels=5, fmt="%.0f",
                title_font_size=14, label_font_size=12)
            self._bar_added = True

    # ----------------------------------------------------------------- update
    def step(self) -> int:
        """Drain the source once and update the scene (not render). Returns how many samples arrived."""
        samples = self.source.drain()
        self.ingest(samples)
        now = time.monotonic()
        if now - self._hud_time >= self.options.hud_interval_s:
            self._update_hud()
            self._hud_time = now
        self.frames += 1
        return len(samples)

    def ingest(self, samples: list[Sample]) -> None:
        """Integrate and draw new samples (any number, any mix of sensors)."""
        by_sensor: dict[str, list[Sample]] = {}
        for s in samples:
            by_sensor.setdefault(s.sensor_id, []).append(s)
        for sensor_id, rows in by_sensor.items():
            body = self._body(sensor_id)
            t, q, speed = body.track.ingest(rows)
            if not len(t):
                continue
            t_line = self.time_line(sensor_id, t)
            if self._t_zero is None:
                self._t_zero = float(t_line[0])
            if self.rig_scene is not None:
                values = self._colour_values(body, t_line - self._t_zero, q, speed)
                self.rig_scene.append(sensor_id, q, values, t_line)
                if np.isfinite(values).any():
                    self._value_max = max(self._value_max, float(np.nanmax(values)))
                continue
            if self.options.mount_q_body_sensor is not None:
                q = quat.multiply(q, quat.conjugate(self.options.mount_q_body_sensor))
            t_rel = t_line - self._t_zero
            values = self._colour_values(body, t_rel, q, speed)
            body.sweep.append(pointer_tip_path(q), quat_to_matrices(q), values)
            if np.isfinite(values).any():
                self._value_max = max(self._value_max, float(np.nanmax(values)))
            self._move_body(body)
        if by_sensor:
            if self.rig_scene is not None:
                self.rig_scene.end_frame()
            self._update_colour_range()
            self._update_camera()

    def time_line(self, sensor_id: str, t_device_s):
        """The view's time line (s) for a sensor's device times: the device clock itself with one source, the host
        clock when the source merges several (``host_time``: each device has its own clock)."""
        to_host = getattr(self.source, "host_time", None)
        return t_device_s if to_host is None else to_host(sensor_id, t_device_s)

    def _colour_values(self, body: _Body, t_rel: np.ndarray, q: np.ndarray, speed_rad_s: np.ndarray) -> np.ndarray:
        """Colour scalars of new samples: time (s from the first sample), |ω| (deg/s) or the error against the
        reference (deg, NaN where it has none); the newest error goes to the HUD whatever the colouring."""
        mode = self.options.colour
        ref = self.options.reference
        err = None
        if ref is not None:
            err = np.degrees(quat.angle_between_rad(ref(t_rel), q))
            finite = np.isfinite(err)
            if finite.any():
                body.last_error_deg = float(err[finite][-1])
        if mode == "speed":
            return np.degrees(speed_rad_s)
        if mode == "error" and err is not None:
            return err
        return t_rel

    def _update_colour_range(self, exact: bool = False) -> None:
        """Fit the colour map to the values drawn. A change re-maps every drawn vertex and re-rasterises the colour
        bar's labels (together ~2.5 ms a frame in software rendering), so while streaming the range grows through
        round values (1, 2, 5 × 10^k, labelled at round steps): a handful of changes per decade of time instead of
        one every few frames. ``exact`` (stills) fits it tightly."""
        if self.options.colour == "speed":
            hi = self.options.speed_range_dps
        else:
            hi = max(self._value_max, 1e-3)
            if not exact:
                current = self._lut.scalar_range[1]
                if hi <= current:
                    return
                hi = round_ceiling(hi)
        rng = (0.0, max(hi, 1e-3))
        if tuple(self._lut.scalar_range) == rng:
            return
        self._lut.scalar_range = rng
        for body in self.bodies.values():
            for a in body.ribbon_actors:
                a.mapper.scalar_range = rng
        if self._bar is not None:
            n_labels, fmt = bar_labels(rng[1])
            self._bar.SetNumberOfLabels(n_labels)
            self._bar.SetLabelFormat(fmt)

    def body_q(self, body: _Body) -> np.ndarray:
        """Newest ``q_ref_body`` (4,) of a sensor's body (its mount applied)."""
        q = body.track.q
        if self.options.mount_q_body_sensor is not None:
            q = quat.multiply(q, quat.conjugate(self.options.mount_q_body_sensor))
        return q

    def _move_body(self, body: _Body) -> None:
        if body.sweep is None:
            return
        rot = quat_to_matrices(self.body_q(body)[None])[0]
        m = scene.pose_matrix(rot)
        for a in body.actors:
            a.user_matrix = m
        body.tip_actor.position = rot @ BODY_X

    def _update_camera(self) -> None:
        if not self.options.follow or not self.bodies or self.rig_scene is not None:
            return
        body = next(iter(self.bodies.values()))
        tip = quat_to_matrices(self.body_q(body)[None])[0] @ BODY_X
        direction = tip + np.array([0.0, 0.0, 0.7])
        direction /= np.linalg.norm(direction)
        self.plotter.camera_position = [tuple(4.4 * direction), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)]

    def aim_camera(self, distance: float = 4.7) -> None:
        """Fixed camera looking at the origin from the side of the sphere where the trails are (world z up)."""
        pts = [b.sweep.frozen_vertices() for b in self.bodies.values() if b.sweep is not None]
        pts += [b.sweep.recent_vertices() for b in self.bodies.values() if b.sweep is not None]
        origin, scale = np.zeros(3), 1.0
        if self.rig_scene is not None:
            pts.append(self.rig_scene.vertices())
            origin, scale = self.rig_scene.centre, self.rig_scene.radius
        pts = np.vstack([p for p in pts if len(p)] or [origin[None]]).astype(np.float64)
        centre = (pts.mean(axis=0) - origin) / scale
        horizontal = np.array([centre[0], centre[1], 0.0])
        if np.linalg.norm(horizontal) < 0.15:
            eye = np.asarray(scene.FIXED_CAMERA[0]) / np.linalg.norm(scene.FIXED_CAMERA[0])
            self.plotter.camera_position = [tuple(origin + scale * distance * eye), tuple(origin), (0.0, 0.0, 1.0)]
            return
        horizontal /= np.linalg.norm(horizontal)
        # Look from 35° to the side of the trail and 30° above it, so the trail sits off-centre on the near side.
        side = np.cross([0.0, 0.0, 1.0], horizontal)
        direction = np.cos(np.radians(35)) * horizontal + np.sin(np.radians(35)) * side
        elevation = np.clip(centre[2], -0.6, 0.6) + 0.55
        eye = direction * np.cos(elevation) + np.array([0.0, 0.0, np.sin(elevation)])
        self.plotter.camera_position = [tuple(origin + scale * distance * eye), tuple(origin), (0.0, 0.0, 1.0)]

    def toggle_follow(self) -> None:
        self.options.follow = not self.options.follow
        if not self.options.follow:
            self.plotter.camera_position = scene.FIXED_CAMERA
        self._update_camera()

    def toggle_help(self) -> None:
        self.options.show_help = not self.options.show_help
        self._help.SetText(0, HELP_TEXT if self.options.show_help else "h: help")

    def seek(self, t_s: float) -> None:
        """Replay sources: clear the trails and jump to log time ``t_s``; the next :meth:`step` redraws up to it."""
        self.reset()
        self.source.seek(t_s)

    def reset(self) -> None:
        """Forget every trail and orientation (before a seek): the next samples start from the beginning."""
        for body in self.bodies.values():
            if body.sweep is not None:
                body.sweep.clear()
            body.track = self._new_track(body.track.sensor_id)
        if self.rig_scene is not None:
            self.rig_scene.clear()
        self._t_zero = None
        self._value_max = 1e-3

    # -------------------------------------------------------------------- HUD
    def hud_text(self) -> str:
        """The HUD as text (also what the window shows, top right)."""
        lines = []
        t_now = None
        for sid, body in self.bodies.items():
            tr = body.track
            if tr.t_last_s is not None and self._t_zero is not None:
                t_now = max(t_now or -math.inf, float(self.time_line(sid, tr.t_last_s)) - self._t_zero)
            rate = tr.sample_rate_hz
            bias = tr.integrator.bias_rad_s
            lines.append(f"{sid}: {rate:7.1f} Hz  {tr.samples} samples")
            lines.append(f"  gaps {tr.gaps}  late/dropped {tr.dropped}")
            lines.append(f"  bias [{bias[0]:+.4f} {bias[1]:+.4f} {bias[2]:+.4f}] rad/s")
            if math.isfinite(body.last_error_deg):
                lines.append(f"  error {body.last_error_deg:6.2f} deg")
        statuses = getattr(self.source, "statuses", None)
        if statuses is None:
            st = getattr(self.source, "status", None)
            statuses = [] if st is None else [st]
        for st in statuses:
            port = getattr(st, "port", "")
            conn = "" if getattr(st, "connected", True) else "  DISCONNECTED"
            lines.append(f"{port}{conn}")
            lines.append(f"  checksum errors {getattr(st, 'checksum_errors', 0)}  "
                         f"skipped {getattr(st, 'bytes_skipped', 0)} B")
            dropped = getattr(st, "queue_dropped", 0)
            reconnects = getattr(st, "reconnects", 0)
            if dropped or reconnects:
                lines.append(f"  queue dropped {dropped}  reconnects {reconnects}")
            err = getattr(st, "last_error", "")
            if err:
                lines.append(f"  {err[:48]}")
        if t_now is not None:
            clock = ""
            if self.clock is not None:
                clock = "  paused" if self.clock.paused else f"  x{self.clock.speed:g}"
            lines.append(f"t = {t_now:8.2f} s{clock}")
        if hasattr(self.source, "position_s"):
            lines.append(f"replay {self.source.position_s:7.1f} / {self.source.duration_s:.1f} s")
        return "\n".join(lines)

    def _update_hud(self) -> None:
        self._hud.SetText(3, self.hud_text())   # 3: upper right corner

    # -------------------------------------------------------------- offscreen
    def render(self) -> None:
        """Draw a frame now (offscreen too: pyvista's ``render()`` does nothing before ``show()``, and its
        ``screenshot()`` renders only the first time)."""
        self.plotter.render_window.Render()

    def image(self) -> np.ndarray:
        """Render and return the frame as an (H, W, 3) uint8 array (the HUD brought up to date first)."""
        self._update_hud()
        self._update_colour_range(exact=True)
        self.render()
        return np.asarray(self.plotter.screenshot(None, return_img=True))

    def save_screenshot(self, path: str | Path) -> None:
        """Render and write a PNG (the HUD and the colour map brought up to date first)."""
        self._update_hud()
        self._update_colour_range(exact=True)
        self.render()
        self.plotter.screenshot(str(path))
