"""Colours of the trails (numpy only): a colour map over a range of values, one colour (or one map) per traced point
of a rig, and older parts faded towards the background.

A :class:`Painter` is the ``paint(values, times)`` of a :class:`imurig.viz.trail.StreamingSweep`: it maps each
vertex's colour value through its table over ``[lo, hi]`` (the way VTK's lookup table does: ``floor`` of the
fraction times the table size, clamped; NaN grey) and, with a ``window_s``, blends it towards the background by
its age ``now - time``: unchanged when new, :data:`FADE_MAX` of the way when it leaves the window.
"""
from __future__ import annotations

import numpy as np

#: distinct colours for the traced points of a rig (Tableau 10, without its grey), in rig order
POINT_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#17becf", "#8c564b", "#e377c2",
                 "#bcbd22")
FADE_TO = (0.925, 0.941, 0.961)       # the view's background, between its two gradient colours
FADE_MAX = 0.92                       # how far towards the background a vertex is when it leaves the window
FADE_POWER = 1.4                      # > 1: the newest part keeps its colour longer
NAN_RGB = (0.62, 0.62, 0.62)
TABLE_SIZE = 256


def hex_rgb(colour: str) -> np.ndarray:
    """``"#rrggbb"`` -> (3,) floats in [0, 1]."""
    c = colour.lstrip("#")
    return np.array([int(c[i:i + 2], 16) / 255.0 for i in (0, 2, 4)])


def point_colour(index: int) -> np.ndarray:
    """The colour of a rig's ``index``-th traced point (the palette repeats after nine)."""
    return hex_rgb(POINT_COLOURS[index % len(POINT_COLOURS)])


def cmap_table(name: str, n: int = TABLE_SIZE) -> np.ndarray:
    """(n, 3) RGB of a matplotlib colour map (pyvista's lookup table of it)."""
    import pyvista as pv

    lut = pv.LookupTable(cmap=name, n_values=n)
    return np.array([lut.GetTableValue(i)[:3] for i in range(n)])


def ramp_table(rgb: np.ndarray, n: int = TABLE_SIZE) -> np.ndarray:
    """One point's own colour map: from a pale tint of ``rgb`` (low values) through the colour to a dark shade
    (high values), so that every point of a rig keeps its hue whatever the value."""
    rgb = np.asarray(rgb, dtype=np.float64)
    u = np.linspace(0.0, 1.0, n)[:, None]
    pale = 0.75 + 0.25 * rgb
    dark = 0.6 * rgb
    return np.where(u < 0.6, pale + (rgb - pale) * (u / 0.6), rgb + (dark - rgb) * ((u - 0.6) / 0.4))


class Painter:
    """Vertex colours from colour values and times (module docstring). ``table`` (n, 3) floats in [0, 1]; ``lo``,
    ``hi`` the value range; ``window_s`` the age (s) over which a vertex fades (None: no fading); ``now`` the
    newest time (same clock as the times)."""

    def __init__(self, table: np.ndarray, background=FADE_TO, window_s: float | None = None) -> None:
        self.table = np.asarray(table, dtype=np.float64)
        self.background = np.asarray(background, dtype=np.float64)
        self.lo, self.hi = 0.0, 1.0
        self.window_s = window_s
        self.now = 0.0

    def __call__(self, values: np.ndarray, times: np.ndarray) -> np.ndarray:
        v = np.asarray(values, dtype=np.float64)
        n = len(self.table)
        span = self.hi - self.lo if self.hi > self.lo else 1.0
        idx = np.floor((v - self.lo) / span * n)        # (NaN stays NaN, without a warning; ±inf clip to the ends)
        nan = np.isnan(idx)
        np.clip(idx, 0, n - 1, out=idx)
        if nan.any():
            idx[nan] = 0
            rgb = self.table[idx.astype(np.intp)]
            rgb[nan] = NAN_RGB
        else:
            rgb = self.table[idx.astype(np.intp)]
        times = np.asarray(times, dtype=np.float64)
        # rings no older than `now` are not faded (age 0: the same colours), so new rings skip the blend
        if self.window_s and len(times) and times.min() < self.now:
            age = (self.now - times) / self.window_s
            np.clip(age, 0.0, 1.0, out=age)
            f = (FADE_MAX * age ** FADE_POWER)[:, None]
            rgb = rgb * (1.0 - f) + self.background * f
        return (rgb * 255.0 + 0.5).astype(np.uint8)
