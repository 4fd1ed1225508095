"""The noise of a static recording: its still stretch checked, then the Allan curve and figures per sensor and axis.

The samples must be evenly spaced and complete: a gap in the device clock, or one the decoder flags, is refused;
host receive times (a protocol without a clock of its own) arrive in bursts, so their mean pace is the rate.

A recording is *still* where every 1 s window (non-overlapping) of it is: each gyro axis' window mean within
:data:`GYRO_MOTION_RAD_S` of the median window mean (the gyro's rest value is its bias, whatever the orientation),
each accelerometer axis' window mean within :data:`ACCEL_MOTION_M_S2` of the median (≈ 0.6° of tilt), and no
window's gyro spread above :data:`SPREAD_RATIO` times the median spread (a tap, a vibration). An Allan deviation of
a moving "static" recording measures the motion, not the sensor: :func:`noise_report` refuses it, naming where the
sensor moves and the longest still stretch (:func:`still_stretches`) to give instead.

The figures (:mod:`imurig.rig.calibration.allan`) are SI inside; :func:`datasheet_figures` gives them also in the
units datasheets use: °/√h, °/h and °/h/√h for a gyro; m/s/√h, µg and m/s/h/√h for an accelerometer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imurig.drivers.sample import FLAG_GAP_BEFORE, FLAG_HOST_TIME, SampleBlock
from imurig.errors import InputError
from imurig.rig.calibration.allan import MIN_CLUSTERS, MIN_TAUS, AllanAxis, allan_axes, octave_m

GYRO_MOTION_RAD_S = 0.01      # ≈ 0.57 °/s: beyond any MEMS bias drift over a static stretch
ACCEL_MOTION_M_S2 = 0.1       # ≈ 0.6° of tilt against gravity
SPREAD_RATIO = 4.0            # a window this much noisier than the median one holds a tap or a vibration
WINDOW_S = 1.0
STANDARD_GRAVITY_M_S2 = 9.80665
AXES = ("x", "y", "z")
#: sensor -> (block field, SI unit of the rate, of N, of B, of K)
SENSORS = {"gyro": ("gyro_rad_s", "rad/s", "rad/√s", "rad/s", "rad/s/√s"),
           "accel": ("accel_m_s2", "m/s²", "m/s/√s", "m/s²", "m/s²/√s")}


class MovingRecording(InputError):
    """A "static" recording whose sensor moves; ``still`` holds its still stretches ``(t0_s, t1_s)``, longest
    first (may be empty)."""

    def __init__(self, message: str, still: list[tuple[float, float]]):
        super().__init__(message, param="window_s")
        self.still = still


@dataclass(frozen=True)
class SensorNoise:
    """One sensor's (``"gyro"`` or ``"accel"``) Allan curves and figures, one :class:`AllanAxis` per axis x, y, z."""

    sensor: str
    unit: str
    axes: tuple[AllanAxis, ...]


@dataclass(frozen=True)
class NoiseReport:
    """The noise of one IMU over the still stretch ``t0_s``–``t1_s`` (s, the recording's clock)."""

    sensor_id: str
    rate_hz: float
    t0_s: float
    t1_s: float
    samples: int
    sensors: tuple[SensorNoise, ...]

    @property
    def duration_s(self) -> float:
        return self.samples / self.rate_hz


def _windows(values: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Means and standard deviations (k, 3) of the ``k = len // n`` whole windows of ``n`` rows."""
    k = len(values) // n
    if not k:
        return np.zeros((0, values.shape[1])), np.zeros((0, values.shape[1]))
    w = values[:k * n].reshape(k, n, -1)
    return w.mean(axis=1), w.std(axis=1)


@dataclass(frozen=True)
class Motion:
    """Which 1 s windows of a block move (``moving``, one per ``window_rows`` rows), and why the first one does."""

    moving: np.ndarray
    window_rows: int
    first: str                  # "" when still


def sample_rate_hz(block: SampleBlock) -> float:
    """The sampling rate (Hz): one over the median step of the device clock; for host receive times, which come
    in bursts (one time per read), the mean pace."""
    t = np.asarray(block.t_s, dtype=np.float64)
    if (np.asarray(block.flags) & FLAG_HOST_TIME).any():
        return (len(t) - 1) / float(t[-1] - t[0])
    return 1.0 / float(np.median(np.diff(t)))


def find_motion(block: SampleBlock, rate_hz: float) -> Motion:
    """Which 1 s windows of ``block`` move (module docstring), and the first one's reason (axis, size, time).

    A window moves when its gyro spread is :data:`SPREAD_RATIO` times the median window's, when its accelerometer
    mean steps by more than half :data:`ACCEL_MOTION_M_S2` from a neighbour's, or when its gyro or accelerometer
    mean is off the rest value (the median over the windows that pass the first two tests) by more than
    :data:`GYRO_MOTION_RAD_S` or :data:`ACCEL_MOTION_M_S2`."""
    n = max(8, int(round(WINDOW_S * rate_hz)))
    g_mean, g_std = _windows(block.gyro_rad_s, n)
    k = len(g_mean)
    moving = np.zeros(k, dtype=bool)
    reasons = [""] * k

    def flag(dev: np.ndarray, limit: float, what: str, labels: tuple[str, ...] = AXES) -> None:
        for w, col in zip(*np.nonzero(dev > limit)):
            if not moving[w]:
                moving[w] = True
                reasons[w] = f"{what.format(axis=labels[col], value=dev[w, col])} (still: within {limit:g})"

    if not k:
        return Motion(moving, n, "")
    spread = g_std.max(axis=1)
    ratio = spread / max(float(np.median(spread)), 1e-12)
    flag(ratio[:, None], SPREAD_RATIO, "gyro spread {value:.3g} times the median window's", ("",))
    accel = block.accel_m_s2 is not None and bool(np.isfinite(block.accel_m_s2).all())
    if accel:
        a_mean, _ = _windows(block.accel_m_s2, n)
        step = np.abs(np.diff(a_mean, axis=0))
        both = np.zeros((k, 3))
        both[1:] = step
        both[:-1] = np.maximum(both[:-1], step)
        flag(both, ACCEL_MOTION_M_S2 / 2, "accel {axis} steps {value:.3g} m/s² between seconds")
    rest = ~moving if (~moving).any() else np.ones(k, dtype=bool)
    flag(np.abs(g_mean - np.median(g_mean[rest], axis=0)), GYRO_MOTION_RAD_S,
         "gyro {axis} {value:.3g} rad/s off its rest value")
    if accel:
        flag(np.abs(a_mean - np.median(a_mean[rest], axis=0)), ACCEL_MOTION_M_S2,
             "accel {axis} {value:.3g} m/s² off its rest value")
    first = ""
    if moving.any():
        w = int(np.flatnonzero(moving)[0])
        t0 = block.t_s[w * n]
        first = f"{reasons[w]} at {t0:.1f}-{t0 + n / rate_hz:.1f} s"
    return Motion(moving, n, first)


def still_stretches(block: SampleBlock) -> list[tuple[float, float]]:
    """The still stretches of ``block`` as ``(t0_s, t1_s)``, longest first: the runs of windows that
    :func:`find_motion` finds still, each checked again on its own (its own rest value: a stretch may rest in
    another orientation than the others) and cut to its longest still run."""
    rate = sample_rate_hz(block)
    found = []
    todo = [(0, len(block))]
    while todo:
        start, stop = todo.pop()
        part = block.rows(start, stop)
        motion = find_motion(part, rate)
        n = motion.window_rows
        still = ~motion.moving
        edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
        runs = list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))
        if len(runs) == 1 and runs[0] == (0, len(still)):
            found.append((start, start + len(still) * n))
            continue
        todo += [(start + a * n, start + b * n) for a, b in runs if (a, b) != (0, len(still))]
    found.sort(key=lambda r: r[0] - r[1])
    return [(float(block.t_s[a]), float(block.t_s[b - 1])) for a, b in found]


def _window_text(stretch: tuple[float, float]) -> str:
    return f"{stretch[0]:.1f},{stretch[1]:.1f}"


def noise_report(block: SampleBlock, *, window_s: tuple[float, float] | None = None, max_tau_s: float | None = None,
                 sensors: tuple[str, ...] = ("gyro", "accel"), source: str = "") -> NoiseReport:
    """The Allan curves and noise figures of ``block`` (one sensor's samples, SI) over ``window_s`` (s, its clock;
    default the whole block), for ``sensors`` it has, at octave τ up to ``max_tau_s`` (default a
    :data:`~imurig.rig.calibration.allan.MIN_CLUSTERS`-th of the stretch).

    Raises :class:`InputError` (naming ``source``, the file) when the stretch moves (where, and the longest still
    stretch to give as ``window``), has a gap or a non-finite sample, is too short for ``max_tau_s`` (or for a
    curve at all), or when the block has none of ``sensors``."""
    where = f"{source}: " if source else ""
    t = np.asarray(block.t_s, dtype=np.float64)
    if window_s is not None:
        t0, t1 = window_s
        rows = np.flatnonzero((t >= t0) & (t <= t1))
        if len(rows) < 2:
            raise InputError(f"{where}window {t0:g}-{t1:g} s holds {len(rows)} samples; the recording spans "
                             f"{t[0]:.1f}-{t[-1]:.1f} s", param="window_s")
        block = block.rows(int(rows[0]), int(rows[-1]) + 1)
        t = block.t_s
    if len(t) < 2:
        raise InputError(f"{where}{len(t)} samples: no noise to measure")
    flags = np.asarray(block.flags)
    dropped = np.flatnonzero(flags[1:] & FLAG_GAP_BEFORE) + 1
    if len(dropped):
        i = int(dropped[0])
        raise InputError(f"{where}samples are missing before {t[i]:.3f} s (the decoder saw a gap): the Allan "
                         f"deviation needs every sample; give a window without gaps", param="window_s")
    rate = sample_rate_hz(block)
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"{where}the samples' times do not advance ({t[0]:.3f}-{t[-1]:.3f} s)")
    if not (flags & FLAG_HOST_TIME).any():
        dt = np.diff(t)
        gap = np.flatnonzero(dt > 1.5 / rate)
        if len(gap):
            i = int(gap[0])
            raise InputError(f"{where}a gap of {dt[i]:.3g} s at {t[i]:.3f} s: the Allan deviation needs evenly "
                             f"spaced samples; give a window without gaps", param="window_s")
    present = [s for s in sensors if getattr(block, SENSORS[s][0]) is not None]
    if not present:
        raise InputError(f"{where}no {' or '.join(sensors)} samples to measure", param="sensors")
    for s in present:
        bad = ~np.isfinite(getattr(block, SENSORS[s][0])).all(axis=1)
        if bad.any():
            raise InputError(f"{where}{bad.sum()} {s} samples are missing (first at {t[np.argmax(bad)]:.3f} s); "
                             f"give a window without them", param="window_s")
    motion = find_motion(block, rate)
    if motion.moving.any():
        still = still_stretches(block)
        hint = (f"; the longest still stretch is {still[0][0]:.1f}-{still[0][1]:.1f} s: measure that (window_s "
                f"{_window_text(still[0])})" if still else "; it rests nowhere for 1 s")
        raise MovingRecording(f"{where}the sensor moves in this static recording: {motion.first}{hint}", still)
    n = len(t)
    span = n / rate
    longest = n // MIN_CLUSTERS
    if max_tau_s is not None:
        max_m = int(math.floor(max_tau_s * rate + 1e-9))
        if max_m > longest:
            raise InputError(f"{where}{span:.1f} s of data hold τ up to {longest / rate:.3g} s ({MIN_CLUSTERS} "
                             f"clusters of the longest τ); τ = {max_tau_s:g} s needs at least "
                             f"{MIN_CLUSTERS * max_tau_s:.0f} s at rest: record longer, or give a shorter max_tau",
                             param="max_tau_s")
    else:
        max_m = longest
    m = octave_m(n, max_m)
    if len(m) < MIN_TAUS:
        need = MIN_CLUSTERS * 2 ** (MIN_TAUS - 1) / rate
        raise InputError(f"{where}{span:.2f} s ({n} samples) at rest is too short for an Allan curve: it needs at "
                         f"least {MIN_TAUS} octave τ values, so at least {need:.2g} s"
                         f"{' and a longer max_tau' if max_tau_s is not None else ''}",
                         param="max_tau_s" if max_tau_s is not None else None)
    out = []
    for s in present:
        field, unit = SENSORS[s][:2]
        out.append(SensorNoise(s, unit, tuple(allan_axes(getattr(block, field), rate, m))))
    return NoiseReport(block.sensor_id, rate, float(t[0]), float(t[-1]), n, tuple(out))


def datasheet_figures(sensor: str, axis: AllanAxis) -> dict[str, tuple[float, str]]:
    """The figures of one axis as a datasheet gives them, with the SI value beside: ``{name: (value, unit)}``."""
    deg = 180.0 / math.pi
    n, b, k = axis.white, axis.bias_instability, axis.rate_random_walk
    if sensor == "gyro":
        return {"angle random walk": (n * deg * 60.0, "°/√h"),
                "angle random walk SI": (n, "rad/√s"),
                "rate noise density": (n * deg, "°/s/√Hz"),
                "bias instability": (b * deg * 3600.0, "°/h"),
                "bias instability SI": (b, "rad/s"),
                "rate random walk": (k * deg * 3600.0 * 60.0, "°/h/√h"),
                "rate random walk SI": (k, "rad/s/√s")}
    g = STANDARD_GRAVITY_M_S2
    return {"velocity random walk": (n * 60.0, "m/s/√h"),
            "velocity random walk SI": (n, "m/s/√s"),
            "noise density": (n / g * 1e6, "µg/√Hz"),
            "bias instability": (b / g * 1e6, "µg"),
            "bias instability SI": (b, "m/s²"),
            "acceleration random walk": (k * 3600.0 * 60.0, "m/s/h/√h"),
            "acceleration random walk SI": (k, "m/s²/√s")}
