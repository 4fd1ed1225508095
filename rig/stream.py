"""The rig-side stream: samples of any number of sensors -> orientations -> poses of the whole rig.

One pipeline for live, replay and offline work::

    sources (one per sensor) -> sensor calibration -> device clock on the host clock -> gyro bias -> estimator
        -> mounts -> rig posing -> PoseFrame (time, each body's orientation and pose, each traced point, what the
        HUD shows)

:class:`RigStream` runs it incrementally: :meth:`RigStream.step` drains every source once (a live view calls it once
per frame) and returns the poses completed since the last call. :func:`pose_batch` runs the same stages on whole
sample blocks at once (integrate, export) and gives the same poses (``batch ≡ stream``, to 1e-12, for the same
estimator, method, bias and sample rate).

Stages:

- **Samples**: each source yields the samples of one sensor (``drain() -> list[Sample]``, and ``status``, its
  :class:`~imurig.drivers.source_status.SourceStatus`: a ``drivers`` serial source or replay source); the rig's
  sensor id is the key it is given under.
- **Calibration** (:class:`imurig.rig.estimate.sensor_calibration.SensorCalibration`, the rig file's
  ``[sensor.ID]`` table, or :attr:`SensorSetup.calibration`): each read's block corrected at once
  (:meth:`~imurig.rig.estimate.sensor_calibration.SensorCalibration.apply_block`, vectorised), before the bias and
  the estimator, which thus only ever see corrected samples (VQF and imufusion take calibrated inputs: this is
  where they get them); with ``hand_over`` the samples handed on (the standard channels) are the corrected ones.
- **Clock**: with one sensor the time line is its device clock. With several, each sensor's device times are put on
  the host receive clock (``to_host``: a serial source's ``clock_map``, or a recording's offline map), so that
  every device's samples meet on one time line.
- **Bias** (:class:`imurig.rig.estimate.bias.BiasSpec`): none, fixed, or ``auto`` (found from rest online,
  :class:`imurig.rig.estimate.bias.OnlineBias`); subtracted before the estimator.
- **Estimator**: any of :data:`imurig.rig.estimate.estimators.ESTIMATORS`, at the sensor's nominal rate (given, or
  the median of its first :data:`imurig.rig.estimate.integrate.NOMINAL_WARMUP_STEPS` steps: those samples wait until
  it is known); ``auto`` lets each sensor take the best it can run
  (:func:`imurig.rig.estimate.estimators.resolve_estimator`: VQF with an accelerometer, else the gyro).
- **Heading** (:mod:`imurig.rig.heading_stage`): a 6D estimate starts in the heading of its body's rig-file pose,
  and a joint-held body's heading follows its parent's (causally per pose frame in the stream and in
  :func:`pose_batch` by default, smoothed over the whole run with ``StreamParams.joint_heading = "offline"``).
- **Posing**: one sensor, every kept sample is posed. Several: the rig is posed at every sample of its first
  sensor (the *lead*), the others slerped to that time; a lead sample waits until every other sensor has a sample
  at or after it, but no longer than ``max_lag_s``: a sensor that lags more (stopped, unplugged) is held at its
  newest orientation (identity before its first sample) and those poses are counted (``held_poses``), so a lost
  sensor other than the lead never stalls the rest. Nor does a lost lead: when it has been silent ``max_lag_s``
  longer than the freshest sensor (or has not yet spoken ``max_lag_s`` after the first sample of any), the freshest
  becomes the lead from the newest pose on (:attr:`RigStream.lead_changes`), and the old lead is held like any
  lagging sensor until its samples come back; it is slerped again from then on, and stays an other sensor. A
  silence longer than ``max_lag_s`` is never slerped over: the poses made in it hold the orientation from before
  it (counted as held), whether they were made before the sensor came back or after.
- **Tare** (:meth:`RigStream.tare`): the current orientation of every body becomes its rig-file pose
  (``Body.q_ref_body_pose``, identity where the rig has none), by a constant rotation of each sensor's reference
  frame (about the world z axis only, for a heading reset) applied to everything posed after it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable, Mapping, Protocol

import numpy as np

from imurig import quat
from imurig.drivers.sample import FLAG_GAP_BEFORE, Sample, SampleBlock, concat_blocks, samples_to_block
from imurig.drivers.source_status import NO_SOURCE_STATUS, SourceStatus
from imurig.errors import InputError
from imurig.rig.applied_calibration import calibrated_block, corrected_samples
from imurig.rig.estimate.bias import BiasSpec, OnlineBias
from imurig.rig.estimate.estimators import (
    AUTO_ESTIMATOR,
    Estimator,
    FusionParams,
    estimator_class,
    preload_estimator,
    usable_rows,
    valid_rows,
)
from imurig.rig.estimate.joint_heading import turned
from imurig.rig.estimate.joint_heading import warm_up as heading_warm_up
from imurig.rig.heading_stage import HeadingStage
from imurig.rig.estimate.integrate import NOMINAL_WARMUP_STEPS, REPORT_TIMES, invalid_summary, nominal_step_s, warm_up
from imurig.rig.estimate.sensor_calibration import SensorCalibration
from imurig.rig.model import Rig

#: longest wait (s, on the time line) for a sensor's samples before the lead's are posed with its newest orientation
MAX_LAG_S = 0.5


@dataclass(frozen=True)
class StreamParams:
    """What every sensor of a stream runs: estimator name, gyro ``method`` (None: the estimator's default), bias
    handling, imufusion settings, and the posing wait ``max_lag_s`` (s)."""

    estimator: str = "gyro"
    method: str | None = None
    bias: BiasSpec = BiasSpec("auto")
    fusion: FusionParams = FusionParams()
    max_lag_s: float = MAX_LAG_S
    #: the joint heading (:mod:`imurig.rig.heading_stage`): "causal", "offline" (smoothed, batch only) or "off"
    joint_heading: str = "causal"

    @classmethod
    def from_options(cls, estimator: str, bias: str, offline: bool = False) -> "StreamParams":
        """The settings an ``--estimator`` and a ``--bias`` option give (``offline``: the whole input is at hand,
        so the bias ``auto`` may look ahead and the joint heading is smoothed). Raises :class:`InputError` naming
        a missing estimator package before any work, and a bias that does not parse."""
        estimator_class(estimator)
        return cls(estimator=estimator, bias=BiasSpec.parse(bias, offline=offline),
                   joint_heading="offline" if offline else "causal")


@dataclass(frozen=True)
class SensorSetup:
    """Per-sensor settings: initial orientation ``q0`` (4,) for the gyro estimator, nominal ``rate_hz`` (None:
    learnt from the first steps), a ``bias`` overriding the stream's, and a ``reference``: a function from the
    sensor's device time since its first sample (s, (N,)) to a reference ``q_ref_sensor`` (N, 4), NaN where there is
    none, against which each orientation's error is computed (the view can colour by it); a reference with an
    ``error_rad(t_rel_s, q)`` method measures the error itself (e.g. heading or inclination only).
    ``calibration``: the sensor's intrinsic calibration, applied to its samples before everything else (None: the
    rig file's ``[sensor.ID]`` table when the stream is given a rig, else none; ``SensorCalibration()`` for none
    whatever the rig says)."""

    q0: np.ndarray | None = None
    rate_hz: float | None = None
    bias: BiasSpec | None = None
    reference: Callable[[np.ndarray], np.ndarray] | None = None
    calibration: SensorCalibration | None = None
    #: feed the estimator the magnetometer (False: a 6D estimate, for a body whose heading its joint holds)
    use_mag: bool = True


@dataclass(frozen=True)
class SensorRows:
    """One sensor's new orientations: device times ``t_s`` (K,) s, ``q_ref_sensor`` (K, 4), angular speed
    ``speed_rad_s`` (K,) (bias removed) and ``error_rad`` (K,) against its reference (NaN without one)."""

    t_s: np.ndarray
    q_ref_sensor: np.ndarray
    speed_rad_s: np.ndarray
    error_rad: np.ndarray
    #: with ``SensorStream.keep_motion``: the gyro (bias removed, rad/s) and accelerometer (m/s²) of each row,
    #: (K, 6) in the sensor frame (a ball joint's heading reads them on the pose times)
    motion: np.ndarray | None = None

    @classmethod
    def empty(cls) -> "SensorRows":
        return cls(np.zeros(0), np.zeros((0, 4)), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class SensorSamples:
    """One sensor's samples handed over with the orientations the stream gave them (what the standard channels
    write): ``samples`` (N) as they came (those with a gyro), ``q_ref_sensor`` (N, 4), a NaN row for a sample the
    stream dropped (out of order, not finite: no estimate)."""

    samples: list[Sample]
    q_ref_sensor: np.ndarray
    #: the samples as one block instead (N rows, ``samples`` empty), when the source was drained as blocks
    block: SampleBlock | None = None


@dataclass(frozen=True)
class SensorStatus:
    """One sensor's health as the HUD and the command line print it: the pipeline's part (estimator, bias, rate,
    samples, gaps, dropped, newest error, and ``invalid``: how many of the dropped were invalid samples) and
    ``source``: its source's own :class:`~imurig.drivers.source_status.SourceStatus` as the source returned it
    (port, connection, checksum errors, ...)."""

    sensor_id: str
    estimator: str
    bias: str
    rate_hz: float
    samples: int
    gaps: int
    dropped: int
    error_deg: float = math.nan
    invalid: int = 0
    source: SourceStatus = NO_SOURCE_STATUS
    #: what the sensor's calibration corrects (``SensorCalibration.describe()``: ``calibrated mag, gyro`` or
    #: ``uncalibrated``)
    calibration: str = "uncalibrated"
    #: the joint that holds its body's heading (``HeadingStage.body_status``: ``hinge to thigh 0.82 ±1.2°``, its
    #: rating now and its heading's 1σ); empty where the heading is the sensor's own
    heading: str = ""


@dataclass(frozen=True)
class PoseFrame:
    """The rig's poses at ``K`` instants (K may be 0: nothing new, the status still fresh).

    ``t_s`` (K,) s on the stream's time line; ``q_ref_body`` and ``poses`` per body: orientation (K, 4) and
    ``T_world_body`` (K, 4, 4) (m); ``points_m`` per traced point: world position (K, 3) m; ``speed_rad_s`` and
    ``error_rad`` per body: its sensor's angular speed and error against the reference (K,) (NaN without one);
    ``q_ref_sensor`` per sensor (K, 4). ``restart``: the stream started over (a seek), so what was drawn before
    belongs to another time line. ``status``: each sensor's :class:`SensorStatus`; ``held_poses``: poses made so far
    with a lagging sensor held. ``lead``: the sensor whose sample times the poses are at ("" with one sensor or in
    a batch); ``lead_rows`` (batch only): the row of the lead sensor's input block each pose is at.
    """

    t_s: np.ndarray
    q_ref_body: dict[str, np.ndarray]
    poses: dict[str, np.ndarray]
    points_m: dict[str, np.ndarray]
    speed_rad_s: dict[str, np.ndarray]
    error_rad: dict[str, np.ndarray]
    q_ref_sensor: dict[str, np.ndarray]
    restart: bool = False
    status: tuple[SensorStatus, ...] = ()
    held_poses: int = 0
    lead: str = ""
    lead_rows: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t_s)


class SampleSource(Protocol):
    """What the stream drains: non-blocking ``drain()`` of new samples, and its health ``status`` (None, or no
    such attribute, for a stand-in that reports none)."""

    status: SourceStatus | None

    def drain(self) -> list[Sample]: ...


def _gap_flags(block: SampleBlock, keep: np.ndarray, carried: bool,
               invalid: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """FLAG_GAP_BEFORE of the kept rows, a flag on a dropped row moved to the next kept one (as the batch integrator
    does), and an ``invalid`` (N,) row flagged too (the step over a dropped invalid sample is a gap); returns the
    flags and whether one is still to carry into the next block."""
    flagged = block.flags & FLAG_GAP_BEFORE
    if not carried and invalid is None and not flagged.any():   # the usual read: no flag to move (same result)
        return np.zeros(int(np.count_nonzero(keep)), dtype=bool), False
    gap = flagged != 0
    if invalid is not None:
        gap = gap | invalid
    if not carried and not gap.any():        # no flag to move (a fast path, same result)
        return np.zeros(int(np.count_nonzero(keep)), dtype=bool), False
    marks = np.cumsum(gap) + int(carried)
    kept = np.flatnonzero(keep)
    if not len(kept):
        return np.zeros(0, dtype=bool), bool(marks[-1]) if len(marks) else carried
    at = marks[kept]
    out = np.diff(np.concatenate([[0], at])) > 0
    return out, bool(marks[-1] > at[-1])


def _concat(a: SampleBlock, b: SampleBlock) -> SampleBlock:
    def cat(x, y, width):
        if x is None and y is None:
            return None
        x = np.full((len(a), width), np.nan) if x is None else x
        y = np.full((len(b), width), np.nan) if y is None else y
        return np.vstack([x, y])

    return SampleBlock(t_s=np.concatenate([a.t_s, b.t_s]), gyro_rad_s=np.vstack([a.gyro_rad_s, b.gyro_rad_s]),
                       accel_m_s2=cat(a.accel_m_s2, b.accel_m_s2, 3), mag=cat(a.mag, b.mag, 3),
                       delta_q_wxyz=cat(a.delta_q_wxyz, b.delta_q_wxyz, 4), flags=np.concatenate([a.flags, b.flags]))


def block_rate_hz(block: SampleBlock, estimator: str = "gyro") -> float:
    """The nominal rate (Hz) :func:`sensor_batch` uses for a whole block: 1 / the median step of its kept rows. A
    replay gives it to its stream (:class:`SensorSetup`) so that replay and batch agree exactly."""
    cls = estimator_class(estimator, block.accel_m_s2 is not None)
    t = block.t_s[valid_rows(block.t_s, block.gyro_rad_s, block.accel_m_s2 if cls.needs_accel else None)]
    if len(t) < 2:
        raise InputError(f"{block.sensor_id or 'sensor'}: fewer than 2 valid samples")
    return 1.0 / nominal_step_s(np.diff(t))


def _positive_steps(t_s: np.ndarray) -> np.ndarray:
    steps = np.diff(t_s)
    return steps[steps > 0]


def warmup_rate_hz(t_s: np.ndarray) -> float:
    """The nominal rate (Hz) a stream learns: 1 / the median of the first :data:`NOMINAL_WARMUP_STEPS` positive
    steps of the kept times ``t_s`` (needs that many; a zero step, between samples given one time, is none), as
    :class:`imurig.rig.estimate.integrate.StreamingIntegrator` learns it."""
    steps = np.sort(_positive_steps(t_s)[:NOMINAL_WARMUP_STEPS])
    mid = NOMINAL_WARMUP_STEPS // 2
    return 1.0 / (0.5 * (steps[mid - 1] + steps[mid]))


class SensorStream:
    """One sensor's stages: kept rows -> bias -> estimator -> error against the reference (incremental).

    :meth:`push` takes the samples of one read and returns the :class:`SensorRows` completed (none while the sample
    rate is still being learnt). Counters: ``samples`` kept, ``dropped`` (out-of-order or invalid), ``invalid``
    (a rate not finite or beyond :data:`imurig.rig.estimate.integrate.MAX_RATE_RAD_S`, or no time: each is a gap before
    the next kept sample, never integrated across) with ``invalid_times_s`` the times of the first
    :data:`imurig.rig.estimate.integrate.REPORT_TIMES` of them (:meth:`invalid_summary` says it as the batch report
    does). A sample at the newest kept one's time is kept (see :func:`imurig.rig.estimate.estimators.valid_rows`).

    With ``hand_over``, the samples pushed as lists are kept until their orientations are out: a push that returns
    rows sets :attr:`handed` (the samples up to the newest of those rows, with which of them were kept, in order);
    a dropped sample after them waits for the next rows, and :meth:`take_rest` gives what still waits.
    """

    def __init__(self, sensor_id: str, params: StreamParams = StreamParams(),
                 setup: SensorSetup = SensorSetup(), hand_over: bool = False) -> None:
        self.sensor_id = sensor_id
        self.params = params
        self.setup = setup
        # auto: decided by the first read (whether the sensor streams an accelerometer)
        self.cls = None if params.estimator == AUTO_ESTIMATOR else estimator_class(params.estimator)
        #: whether the estimator was fed a magnetometer (decided by the first kept row; None before)
        self.fed_mag: bool | None = None
        #: rows carry their gyro and accelerometer (:attr:`SensorRows.motion`): set by a rig with ball joints
        self.keep_motion = False
        self.bias_spec = setup.bias if setup.bias is not None else params.bias
        if self.bias_spec.kind not in ("none", "fixed", "auto"):
            raise InputError(f"sensor {sensor_id}: bias {self.bias_spec.kind!r} looks ahead in the data; a stream "
                             f"takes none, a fixed X,Y,Z or auto (online)", param="bias")
        self.bias_tracker = OnlineBias() if self.bias_spec.kind == "auto" else None
        cal = setup.calibration
        #: the calibration applied to every read (None: none, or one that corrects nothing)
        self.calibration = cal if cal is not None and cal.parts else None
        self.estimator: Estimator | None = None
        self.rate_hz = setup.rate_hz
        self._waiting: SampleBlock | None = None
        self._last_t = -math.inf
        self._carry_gap = False
        self.samples = 0
        self.dropped = 0
        self.invalid = 0
        self.invalid_times_s: list[float] = []
        self.gaps = 0
        self.t_first_s: float | None = None
        self.t_last_s: float | None = None
        self.last_error_rad = math.nan
        self.hand_over = hand_over
        self._taken: list[Sample] = []          # hand_over: samples whose orientation is not out yet
        self._taken_kept: list[bool] = []       # ... and whether each was kept
        self.handed: tuple[list[Sample], np.ndarray] = ([], np.zeros(0, dtype=bool))
        if self.rate_hz is not None and self.cls is not None:
            self._start()

    def _start(self) -> None:
        # the estimator (VQF, imufusion, gyro) is fed the calibrated samples (push corrects each read first)
        q0 = quat.IDENTITY if self.setup.q0 is None else self.setup.q0
        self.estimator = self.cls(self.rate_hz, q0=q0, method=self.params.method, fusion=self.params.fusion)

    def push(self, samples: list[Sample] | SampleBlock) -> SensorRows:
        block = samples if isinstance(samples, SampleBlock) else samples_to_block(samples)
        if not len(block):
            return SensorRows.empty()
        if self.calibration is not None:     # the whole read at once, before bias and estimator
            block = calibrated_block(block, self.calibration)
            if self.hand_over and not isinstance(samples, SampleBlock):     # what the standard channels write
                samples = corrected_samples(samples, block, self.calibration)
        if len(block.flags) and block.flags[0] & FLAG_GAP_BEFORE and block.t_s[0] < self._last_t:
            self._new_segment()
        if self.cls is None:
            self.cls = estimator_class(self.params.estimator, block.accel_m_s2 is not None)
            if self.rate_hz is not None:
                self._start()
        if self.cls.needs_accel and block.accel_m_s2 is None:
            raise InputError(f"sensor {self.sensor_id}: estimator {self.cls.name!r} needs the accelerometer, which "
                             f"these samples do not have; use the gyro estimator", param="estimator")
        usable = usable_rows(block.t_s, block.gyro_rad_s, block.accel_m_s2 if self.cls.needs_accel else None)
        keep = valid_rows(block.t_s, block.gyro_rad_s, last_t_s=self._last_t, usable=usable)
        if self.hand_over:
            if isinstance(samples, SampleBlock):
                self._taken.append(block)       # (calibrated: what the standard channels write)
            else:
                self._taken += [s for s in samples if s.gyro_rad_s is not None]      # the block's rows, in order
            self._taken_kept += keep.tolist()
        invalid = None
        if not usable.all():
            invalid = ~usable
            self.invalid += int(np.count_nonzero(invalid))
            room = REPORT_TIMES - len(self.invalid_times_s)
            if room > 0:
                self.invalid_times_s += [float(x) for x in block.t_s[invalid][:room]]
        gap, self._carry_gap = _gap_flags(block, keep, self._carry_gap, invalid)
        n_kept = int(np.count_nonzero(keep))
        self.dropped += len(keep) - n_kept
        if not n_kept:
            return SensorRows.empty()
        if n_kept == len(block) and not gap.any() and not (block.flags & FLAG_GAP_BEFORE).any():
            kept = block            # the usual read: every row kept, no gap (downstream reads only the gap flag)
        else:
            kept = block.rows(np.flatnonzero(keep))
            kept = replace(kept, flags=np.where(gap, FLAG_GAP_BEFORE, 0).astype(np.int64))
        self._last_t = float(kept.t_s[-1])
        if self.estimator is None:
            self._waiting = kept if self._waiting is None else _concat(self._waiting, kept)
            if len(_positive_steps(self._waiting.t_s)) < NOMINAL_WARMUP_STEPS:
                return SensorRows.empty()
            self.rate_hz = warmup_rate_hz(self._waiting.t_s)
            self._start()
            kept, self._waiting = self._waiting, None
        rows = self._run(kept)
        if self.hand_over:
            self._hand_over()
        return rows

    def _hand_over(self) -> None:
        """:attr:`handed`: the taken samples up to the newest kept one (each kept one has its row now)."""
        flags = self._taken_kept
        if len(self._taken) == 1 and isinstance(self._taken[0], SampleBlock) and all(flags):
            # the usual read: one block, every row kept, all handed (what the general case below gives)
            self.handed = (self._taken, np.ones(len(flags), dtype=bool))
            self._taken, self._taken_kept = [], []
            return
        n = len(flags) - flags[::-1].index(True) if True in flags else 0
        kept = np.array(flags[:n], dtype=bool)
        del self._taken_kept[:n]
        if not any(isinstance(p, SampleBlock) for p in self._taken):
            self.handed = (self._taken[:n], kept)
            del self._taken[:n]
            return
        taken, k = [], 0           # pushed as blocks: the first n rows, a block cut where n ends inside it
        while k < n:
            part = self._taken[0]
            size = len(part) if isinstance(part, SampleBlock) else 1
            if k + size <= n:
                taken.append(self._taken.pop(0))
                k += size
            else:
                taken.append(part.rows(0, n - k))
                self._taken[0] = part.rows(n - k, None)
                k = n
        self.handed = (taken, kept)

    def take_rest(self) -> list:
        """The samples taken (``hand_over``) that have no orientation yet, in order (none are kept after this):
        :class:`Sample` values, or the :class:`SampleBlock` rows of a stream pushed blocks."""
        rest, self._taken, self._taken_kept = self._taken, [], []
        return rest

    def _new_segment(self) -> None:
        """A reconnect restarted the device clock (the block's first sample is flagged FLAG_GAP_BEFORE and earlier
        than the newest kept time): its samples start a new segment instead of being dropped until the new clock
        passes the old one. The estimator holds the orientation across (a gap is never integrated across)."""
        self._last_t = -math.inf
        if self.estimator is not None:
            self.estimator.new_segment()
        elif self._waiting is not None:
            # still learning the rate: the steps before the restart cannot be joined to the new ones
            self.dropped += len(self._waiting)
            self._waiting = None
            self._taken_kept = [False] * len(self._taken_kept)     # they get no orientation

    def _run(self, kept: SampleBlock) -> SensorRows:
        if self.bias_tracker is not None:
            bias = self.bias_tracker.update(kept.t_s, kept.gyro_rad_s)
        else:
            bias = np.array(self.bias_spec.value_rad_s) if self.bias_spec.kind == "fixed" else np.zeros(3)
        gyro = kept.gyro_rad_s - bias
        gap = (kept.flags & FLAG_GAP_BEFORE) != 0
        mag = kept.mag if self.setup.use_mag else None
        if self.fed_mag is None:
            self.fed_mag = bool(mag is not None and np.isfinite(mag[0]).all())
        q = self.estimator.update(kept.t_s, gyro, kept.accel_m_s2, mag, gap, kept.delta_q_wxyz)
        if self.t_first_s is None:
            self.t_first_s = float(kept.t_s[0])
        self.t_last_s = float(kept.t_s[-1])
        self.samples += len(kept)
        self.gaps += int(gap.sum())
        if self.setup.reference is None:      # no reference: no error (NaN), nothing to measure
            err = np.full(len(q), np.nan)
        else:
            err = _error_rad(self.setup.reference, kept.t_s - self.t_first_s, q)
            finite = np.isfinite(err)
            if finite.any():
                self.last_error_rad = float(err[finite][-1])
        motion = None
        if self.keep_motion and kept.accel_m_s2 is not None:
            motion = np.hstack([gyro, kept.accel_m_s2])
        return SensorRows(kept.t_s, q, np.sqrt(np.einsum("ij,ij->i", gyro, gyro)), err, motion)

    def invalid_summary(self) -> str:
        """One phrase on the invalid samples dropped so far (empty when none), worded as the batch report's."""
        return invalid_summary(self.invalid, self.invalid_times_s)

    def describe_bias(self) -> str:
        if self.bias_tracker is not None:
            return self.bias_tracker.describe()
        if self.bias_spec.kind == "fixed":
            return "fixed [" + " ".join(f"{x:+.4f}" for x in self.bias_spec.value_rad_s) + "] rad/s"
        return "none"

    def status(self, source_status: SourceStatus | None = None, heading: str = "") -> SensorStatus:
        """This sensor's :class:`SensorStatus`, holding its source's ``source_status`` as it is (None: a source
        that reports none, :data:`~imurig.drivers.source_status.NO_SOURCE_STATUS`) and the ``heading`` words of
        its body (:attr:`SensorStatus.heading`)."""
        desc = (self.estimator.describe() if self.estimator is not None
                else self.cls.name if self.cls is not None else self.params.estimator)
        span = (self.t_last_s - self.t_first_s) if self.t_first_s is not None else 0.0
        rate = (self.samples - 1) / span if span > 0 else (self.rate_hz or math.nan)
        return SensorStatus(
            sensor_id=self.sensor_id, estimator=desc, bias=self.describe_bias(), rate_hz=float(rate),
            samples=self.samples, gaps=self.gaps, dropped=self.dropped, invalid=self.invalid,
            error_deg=math.degrees(self.last_error_rad),
            source=NO_SOURCE_STATUS if source_status is None else source_status,
            calibration=self.calibration.describe() if self.calibration is not None else "uncalibrated",
            heading=heading)


def _error_rad(reference, t_rel_s: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The error of orientations ``q`` against a reference: its own ``error_rad(t_rel_s, q)`` when it has one (a
    heading or inclination error, say), else the angle to ``reference(t_rel_s)``."""
    if reference is None:
        return np.full(len(q), np.nan)
    measure = getattr(reference, "error_rad", None)
    with np.errstate(invalid="ignore"):
        if measure is not None:
            return np.asarray(measure(t_rel_s, q), dtype=np.float64)
        return quat.angle_between_rad(reference(t_rel_s), q)


def sensor_batch(block: SampleBlock, params: StreamParams = StreamParams(), setup: SensorSetup = SensorSetup(),
                 sensor_id: str = "", keep_motion: bool = False) -> tuple[SensorRows, np.ndarray]:
    """The batch twin of :class:`SensorStream` over a whole block: its :class:`SensorRows` at the kept rows, and the
    kept row indices. The bias may also be ``rest``/``window`` here (they look ahead); the rate defaults to the
    block's median step (a stream without ``rate_hz`` learns it from the first steps instead). ``setup.calibration``
    corrects the block first, as the stream corrects each read. ``keep_motion``: the rows carry their gyro and
    accelerometer (:attr:`SensorRows.motion`), as a stream's with ``keep_motion``."""
    block = calibrated_block(block, setup.calibration)
    if not setup.use_mag and block.mag is not None:
        block = replace(block, mag=None)
    cls = estimator_class(params.estimator, block.accel_m_s2 is not None)
    usable = usable_rows(block.t_s, block.gyro_rad_s, block.accel_m_s2 if cls.needs_accel else None)
    keep = valid_rows(block.t_s, block.gyro_rad_s, usable=usable)
    rows = np.flatnonzero(keep)
    if len(rows) < 2:
        raise InputError(f"{sensor_id or block.sensor_id or 'sensor'}: fewer than 2 valid samples")
    kept = block.rows(rows)
    gap, _ = _gap_flags(block, keep, False, ~usable)   # the step over an invalid sample is a gap, as live
    kept = replace(kept, flags=np.where(gap, FLAG_GAP_BEFORE, 0).astype(np.int64))
    spec = setup.bias if setup.bias is not None else params.bias
    bias, _ = spec.resolve(kept.t_s, kept.gyro_rad_s)
    rate = setup.rate_hz if setup.rate_hz is not None else 1.0 / nominal_step_s(np.diff(kept.t_s))
    q0 = quat.IDENTITY if setup.q0 is None else setup.q0
    q = cls.batch(kept, q0=q0, bias_rad_s=bias, method=params.method, rate_hz=rate, fusion=params.fusion)
    gyro = kept.gyro_rad_s - bias
    err = _error_rad(setup.reference, kept.t_s - kept.t_s[0], q)
    motion = np.hstack([gyro, kept.accel_m_s2]) if keep_motion and kept.accel_m_s2 is not None else None
    return SensorRows(kept.t_s, q, np.sqrt(np.einsum("ij,ij->i", gyro, gyro)), err, motion), rows


class _Pending:
    """One sensor's orientations not yet posed, on the time line (s); a silence longer than ``max_gap_s`` between
    two of them is never slerped over. The newest row let go (:meth:`keep_from`) stays at hand, so that times
    before the first pending one (a sensor back from a silence after all its rows were posed) are held at it."""

    def __init__(self, max_gap_s: float = np.inf) -> None:
        self.max_gap_s = float(max_gap_s)
        self.t = np.zeros(0)
        self.q = np.zeros((0, 4))
        self.speed = np.zeros(0)
        self.err = np.zeros(0)
        self.motion: np.ndarray | None = None                  # (K, 6) gyro and accel, when the rows carry them
        self.last_t = -np.inf
        self._before: tuple[np.ndarray, ...] | None = None     # (t, q, speed, err) of the newest row let go
        self._before_motion: np.ndarray | None = None

    def add(self, t: np.ndarray, rows: SensorRows) -> None:
        # A live clock map may step back a little as it learns the offset: keep the time line monotonic.
        t = np.maximum.accumulate(np.maximum(t, self.last_t))
        self.last_t = float(t[-1])
        self.t = np.concatenate([self.t, t])
        self.q = np.concatenate([self.q, rows.q_ref_sensor])
        self.speed = np.concatenate([self.speed, rows.speed_rad_s])
        self.err = np.concatenate([self.err, rows.error_rad])
        if rows.motion is not None:
            self.motion = rows.motion if self.motion is None else np.vstack([self.motion, rows.motion])

    def keep_from(self, k: int) -> None:
        if k > 0:
            self._before = (self.t[k - 1:k], self.q[k - 1:k], self.speed[k - 1:k], self.err[k - 1:k])
            if self.motion is not None:
                self._before_motion = self.motion[k - 1:k]
        self.t, self.q, self.speed, self.err = self.t[k:], self.q[k:], self.speed[k:], self.err[k:]
        if self.motion is not None:
            self.motion = self.motion[k:]

    def motion_at(self, t: np.ndarray) -> np.ndarray | None:
        """The gyro and accelerometer (M, 6) linearly interpolated to times ``t`` (held at the ends); None when the
        rows carry none."""
        if self.motion is None or len(self.motion) != len(self.t):
            return None
        ts, m = self.t, self.motion
        if self._before_motion is not None and len(t) and len(ts) and t[0] < ts[0]:
            ts, m = np.r_[self._before[0], ts], np.vstack([self._before_motion, m])
        if not len(ts):
            return None
        return np.column_stack([np.interp(t, ts, m[:, c]) for c in range(6)])

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Orientations (M, 4) slerped to times ``t``, speed and error interpolated; held at the ends, and within a
        silence longer than ``max_gap_s`` held at the orientation before it (what the sensor last said: the motion
        in the silence is unknown). Also returns how many of the times fell in such a silence."""
        ends, speed, err, silent = self.ends_at(t)
        q = ends[0] if len(ends) == 1 else quat.slerp(*ends)
        return q, speed, err, silent

    def ends_at(self, t: np.ndarray) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray, int]:
        """:meth:`at` before its slerp: ``(q_from, q_to, u)`` (M, 4), (M, 4), (M,), or ``(q,)`` when there is
        nothing to slerp, so that a rig slerps all its sensors in one call; speed, error, silent count as
        :meth:`at`."""
        ts, q, sp, er = self.t, self.q, self.speed, self.err
        if self._before is not None and len(t) and t[0] < ts[0]:
            bt, bq, bs, be = self._before
            ts, q, sp, er = (np.concatenate([bt, ts]), np.concatenate([bq, q]), np.concatenate([bs, sp]),
                             np.concatenate([be, er]))
        if len(ts) == 1:
            return (np.repeat(q, len(t), axis=0),), np.repeat(sp, len(t)), np.repeat(er, len(t)), 0
        tc = np.minimum(np.maximum(t, ts[0]), ts[-1])         # np.clip's values, without its wrapper's cost
        k = np.searchsorted(ts, tc, side="right") - 1
        np.minimum(np.maximum(k, 0, out=k), len(ts) - 2, out=k)
        t0, t1 = ts[k], ts[k + 1]
        dt = t1 - t0
        u = np.where(dt > 0, (tc - t0) / np.where(dt > 0, dt, 1.0), 1.0)
        speed, err = np.interp(tc, ts, sp), np.interp(tc, ts, er)
        silent = (dt > self.max_gap_s) & (tc < t1)
        n_silent = int(np.count_nonzero(silent))
        if n_silent:
            u = np.where(silent, 0.0, u)
            speed, err = np.where(silent, sp[k], speed), np.where(silent, er[k], err)
        return (q[k], q[k + 1], u), speed, err, n_silent


def start_in_pose(rig: Rig, sensor: str, params: StreamParams, setup: SensorSetup) -> SensorSetup:
    """The gyro estimator of a sensor whose body's calibration pose the rig file states (``pose``) starts with the
    body in it (``q0 = q_ref_body_pose ⊗ q_body_sensor``) unless ``setup`` gives a ``q0``: a rig recorded from
    its calibration pose is drawn as it stood, not with every sensor at the identity."""
    if setup.q0 is not None or params.estimator not in ("gyro", AUTO_ESTIMATOR):
        return setup
    body = next((b for b in rig.bodies if b.sensor == sensor), None)
    if body is None or not body.pose_given:
        return setup
    return replace(setup, q0=quat.normalize(quat.multiply(body.q_ref_body_pose, body.q_body_sensor)))


def rig_setup(rig: Rig, sensor: str, params: StreamParams, setup: SensorSetup,
              heading: HeadingStage | None = None) -> SensorSetup:
    """A sensor's setup as a rig's stream runs it: started in its pose (:func:`start_in_pose`), calibrated by
    the rig file's ``[sensor.ID]`` table (``Rig.calibrations``) unless ``setup`` gives a calibration, and fed the
    magnetometer only where the ``heading`` stage's plan takes the heading from it."""
    setup = start_in_pose(rig, sensor, params, setup)
    if setup.calibration is None and sensor in rig.calibrations:
        setup = replace(setup, calibration=rig.calibrations[sensor])
    if heading is not None and not heading.use_mag.get(sensor, True):
        setup = replace(setup, use_mag=False)
    return setup


def rig_pose(body) -> np.ndarray:
    """A body's calibration pose ``q_ref_body`` from the rig file (``Body.q_ref_body_pose``; identity when the rig
    gives none), the orientation a tare turns it to."""
    q = getattr(body, "q_ref_body_pose", None)
    return quat.IDENTITY.copy() if q is None else quat.normalize(np.asarray(q, dtype=np.float64))


def tare_rotation(body, q_ref_sensor: np.ndarray, heading_only: bool = False) -> np.ndarray:
    """The turn ``C`` of the reference frame that puts ``body`` in its rig-file pose (:func:`rig_pose`) when its
    sensor is at ``q_ref_sensor`` (4,): ``C ⊗ q_ref_sensor ⊗ q_body_sensor* = pose``; ``heading_only``: its twist
    about the world z axis alone (``quat.twist_z``: the body keeps its inclination, takes the pose's heading)."""
    turn = quat.multiply(quat.multiply(rig_pose(body), body.q_body_sensor), quat.conjugate(q_ref_sensor))
    return quat.twist_z(turn) if heading_only else quat.normalize(turn)


def _body_motion(rig: Rig, motion: dict[str, np.ndarray | None] | None
                 ) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """Per body, its sensor's gyro and accelerometer ((N, 3) each) turned into the body frame; None without."""
    if motion is None:
        return None
    return {b.name: (quat.rotate(b.q_body_sensor, motion[b.sensor][:, :3]),
                     quat.rotate(b.q_body_sensor, motion[b.sensor][:, 3:]))
            for b in rig.bodies if b.sensor is not None and motion.get(b.sensor) is not None}


def _body_sensors(rig: Rig) -> dict[str, str]:
    """Each body's driving sensor: its own, else its nearest ancestor's."""
    out: dict[str, str] = {}
    for b in rig.bodies:
        out[b.name] = b.sensor if b.sensor is not None else out[b.parent]
    return out


def _frame(rig: Rig, t: np.ndarray, q: dict[str, np.ndarray], speed: dict[str, np.ndarray],
           err: dict[str, np.ndarray], **extra) -> PoseFrame:
    q_body, poses = rig.pose(q)
    by_body = _body_sensors(rig)
    return PoseFrame(t_s=t, q_ref_body=q_body, poses=poses, points_m=rig.traced_paths(poses=poses),
                     speed_rad_s={b: speed[s] for b, s in by_body.items()},
                     error_rad={b: err[s] for b, s in by_body.items()}, q_ref_sensor=q, **extra)


class RigStream:
    """The incremental pipeline of a rig (see the module docstring).

    Parameters
    ----------
    rig : the rig; its sensor ids are the keys of ``sources``.
    sources : rig sensor id -> a source of that sensor's samples (see :class:`SampleSource`).
    params : :class:`StreamParams` for every sensor; ``setups`` per-sensor :class:`SensorSetup`.
    to_host : rig sensor id -> function from device times to host times (s), for a rig of several sensors; default
        each source's ``clock_map.to_host`` (a live serial source).
    replay : the replay the sources belong to, when they are one (``seek(t)``, ``position_s``, ``duration_s``,
        ``clock``, ``finished``): :meth:`seek` starts the stream over with it.
    hand_over : each :meth:`step` also hands over the samples it gave orientations, with them
        (:attr:`new_samples`; what the standard channels are written from), and :meth:`take_rest` those still
        waiting for one.
    """

    def __init__(self, rig: Rig, sources: Mapping[str, SampleSource], params: StreamParams = StreamParams(),
                 setups: Mapping[str, SensorSetup] | None = None, to_host: Mapping[str, Callable] | None = None,
                 replay=None, hand_over: bool = False) -> None:
        missing = [s for s in rig.sensors if s not in sources]
        if missing:
            raise InputError(f"rig {rig.name or ''}: no source for sensor(s) {', '.join(missing)}", param="sources")
        self.rig = rig
        self.sources = {s: sources[s] for s in rig.sensors}
        self.params = params
        self.setups = dict(setups or {})
        self.replay = replay
        self.hand_over = hand_over
        self.single = len(rig.sensors) == 1
        if self.single:
            self.to_host = {}
        elif to_host is not None:
            self.to_host = dict(to_host)
        else:
            try:
                self.to_host = {s: src.clock_map.to_host for s, src in self.sources.items()}
            except AttributeError:
                raise InputError("a rig of several sensors needs each device clock put on the host clock (to_host)",
                                 param="to_host") from None
        warm_up()
        heading_warm_up()
        # the estimator's package imported now, not in the step that starts the first sensor (a stalled frame)
        preload_estimator(params.estimator)
        #: the heading stage (start headings, joint-held headings): its ``notes`` say once what a user should know
        self.heading = HeadingStage(rig, params.estimator, "off" if params.joint_heading == "off" else "causal")
        self._restart = False
        #: sensor id -> the rotation of its reference frame a tare set (q_tared_ref): kept across seeks, because a
        #: replay started over reproduces the same estimates
        self.tare_rotations: dict[str, np.ndarray] = {}
        #: what the last tare did: "" (none), "full" or "heading"
        self.tared = ""
        self._reset()

    def _reset(self) -> None:
        self.sensors = {s: SensorStream(s, self.params, rig_setup(self.rig, s, self.params,
                                                                  self.setups.get(s, SensorSetup()), self.heading),
                                        hand_over=self.hand_over)
                        for s in self.rig.sensors}
        for j in self.heading.plan.joints:
            if j.kind == "ball":        # their joint-centre accelerations need each row's gyro and accelerometer
                for b in (j.parent, j.child):
                    self.sensors[self.rig.body(b).sensor].keep_motion = True
        self._start_turns: dict[str, np.ndarray | None] = {}     # per sensor, decided by its first rows
        self.heading.reset()
        self.lead = self.rig.sensors[0]
        #: every hand-over of the lead (module docstring): (the newest pose's time on the line then, s, or the new
        #: lead's newest sample's before any pose; the new lead's sensor id)
        self.lead_changes: list[tuple[float, str]] = []
        self._t_posed = -np.inf                      # the newest pose's time on the line (s)
        self._t_first = np.inf                       # the first sample's time on the line, of any sensor (s)
        self._pending = {s: _Pending(self.params.max_lag_s) for s in self.rig.sensors}
        self._newest: dict[str, np.ndarray] = {}
        self._posed: dict[str, np.ndarray] = {}      # newest posed q_ref_sensor per sensor, before the tare
        self.held_poses = 0
        #: each sensor's orientations completed by the last :meth:`step`, at its own sample times (the recorder of
        #: the standard channels writes them with the samples they come from)
        self.new_rows: dict[str, SensorRows] = {}
        #: with ``hand_over``: each sensor's samples the last :meth:`step` gave orientations (and those dropped
        #: before them), with those orientations (tared as the rows are)
        self.new_samples: dict[str, SensorSamples] = {}

    # -- replay control ----------------------------------------------------------------------------------------
    def seek(self, t_s: float) -> None:
        """Start over at replay position ``t_s`` (s): the next :meth:`step` has ``restart`` set and brings every pose
        from the start of the replay to ``t_s`` (the estimators need the whole history)."""
        if self.replay is None:
            raise InputError("only a replay can seek", param="seek")
        self._reset()
        self.replay.seek(t_s)
        self._restart = True

    @property
    def clock(self):
        """The replay's clock (pause, resume, speed), or None live."""
        return self.replay.clock if self.replay is not None else None

    @property
    def position_s(self) -> float:
        return self.replay.position_s if self.replay is not None else math.nan

    @property
    def duration_s(self) -> float:
        return self.replay.duration_s if self.replay is not None else math.nan

    @property
    def finished(self) -> bool:
        return self.replay is not None and self.replay.finished

    # -- tare ------------------------------------------------------------------------------------------------------
    def tare(self, heading_only: bool = False) -> dict[str, np.ndarray]:
        """Make the newest pose of every sensor's body its rig-file pose (:func:`rig_pose`) from the next frame on.

        Each sensor's orientations are turned by a constant rotation ``C`` of its reference frame,
        ``q_ref_sensor ← C ⊗ q_ref_sensor``, so that its body's newest orientation becomes the pose; with
        ``heading_only`` the turn is about the world z axis alone (:func:`tare_rotation`): the body keeps its
        inclination and takes the pose's heading (a heading reset). A tare acts on what is shown now, so a heading
        tare after a full one keeps the full one's tilt. Bodies without a sensor follow their parent. Returns the
        rotations set, by sensor (empty, and nothing changed, before the first pose).
        """
        done: dict[str, np.ndarray] = {}
        for b in self.rig.bodies:
            if b.sensor is None or b.sensor not in self._posed:
                continue
            old = self.tare_rotations.get(b.sensor, quat.IDENTITY)
            turn = tare_rotation(b, quat.multiply(old, self._posed[b.sensor]), heading_only)   # from what is shown
            done[b.sensor] = quat.normalize(quat.multiply(turn, old))
        self.tare_rotations.update(done)
        if done:
            self.tared = "heading" if heading_only else "full"
            self.heading.reset()          # the relative headings just changed: the joint filters start over
        return done

    def _tared(self, q: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``q_ref_sensor`` per sensor with the tare applied; notes each sensor's newest (untared) orientation."""
        for s, qs in q.items():
            if len(qs):
                self._posed[s] = qs[-1].copy()
        if not self.tare_rotations:
            return q
        return {s: quat.multiply(self.tare_rotations[s], qs) if s in self.tare_rotations and len(qs) else qs
                for s, qs in q.items()}

    # -- the pipeline --------------------------------------------------------------------------------------------
    def _started_in_heading(self, sensor: str, rows: SensorRows) -> SensorRows:
        """``rows`` with the sensor's start-heading turn (:mod:`imurig.rig.heading_stage`), decided by its first."""
        if sensor not in self._start_turns:
            ss = self.sensors[sensor]
            self._start_turns[sensor] = self.heading.start_turn(sensor, ss.cls.name, rows.q_ref_sensor[0],
                                                                bool(ss.fed_mag))
        turn = self._start_turns[sensor]
        return rows if turn is None else replace(rows, q_ref_sensor=quat.multiply(turn, rows.q_ref_sensor))

    def step(self) -> PoseFrame:
        """Drain every source once and return the poses completed since the last call."""
        new: dict[str, SensorRows] = {}
        for s, src in self.sources.items():
            drain_block = getattr(src, "drain_block", None)       # a serial source: its reads as one block
            rows = self.sensors[s].push(src.drain() if drain_block is None else drain_block())
            if len(rows):
                rows = self._started_in_heading(s, rows)
                new[s] = rows
                self._newest[s] = rows.q_ref_sensor[-1]
        restart, self._restart = self._restart, False
        extra = dict(restart=restart, status=(), held_poses=self.held_poses)
        if self.single:
            rows = new.get(self.lead, SensorRows.empty())
            frame = _frame(self.rig, rows.t_s, self._tared({self.lead: rows.q_ref_sensor}),
                           {self.lead: rows.speed_rad_s}, {self.lead: rows.error_rad}, **extra)
        else:
            for s, rows in new.items():
                t_host = np.asarray(self.to_host[s](rows.t_s), dtype=np.float64)
                self._pending[s].add(t_host, rows)
                self._t_first = min(self._t_first, float(t_host[0]))
            self._hand_over_lead()
            extra["lead"] = self.lead
            frame = self._pose(extra)
        # tared (and joint-turned, by each body's newest turn) as the poses are, so that the standard channels'
        # orientations match their transforms
        self.new_rows = self._shown_rows(new)
        if self.hand_over:
            self.new_samples = {s: self._handed(s) for s in self.new_rows}
        return replace(frame, status=self.statuses())

    def _shown_rows(self, new: dict[str, SensorRows]) -> dict[str, SensorRows]:
        """Each sensor's ``rows`` with their orientations as the poses show them: the tare, then its body's newest
        joint turn (every turned sensor in one call, row by row the same); the same rows when nothing turns them
        (no tare, no joint turn: the usual live step)."""
        shown = {}
        turns = []
        for s, rows in new.items():
            q = rows.q_ref_sensor
            if s in self.tare_rotations:
                q = quat.multiply(self.tare_rotations[s], q)
            shown[s] = q
            turn = self.heading.latest_turns.get(s)
            if turn is not None:
                turns.append((s, turn))
        if turns:
            both = turned(np.concatenate([shown[s] for s, _ in turns]),
                          np.concatenate([np.full(len(shown[s]), turn) for s, turn in turns]))
            at = 0
            for s, _ in turns:
                shown[s], at = both[at:at + len(shown[s])], at + len(shown[s])
        return {s: rows if shown[s] is rows.q_ref_sensor else replace(rows, q_ref_sensor=shown[s])
                for s, rows in new.items()}

    def _handed(self, sensor: str) -> SensorSamples:
        """The samples a sensor's last push handed over, each with its (tared) row's orientation, NaN if dropped."""
        samples, kept = self.sensors[sensor].handed
        n_kept = int(np.count_nonzero(kept))
        if n_kept != len(self.new_rows[sensor]):      # no hand-over: no samples to hand
            return SensorSamples([], np.zeros((0, 4)))
        if n_kept == len(kept):                       # the usual read: every sample kept, one row each
            q = self.new_rows[sensor].q_ref_sensor
        else:
            q = np.full((len(kept), 4), np.nan)
            q[kept] = self.new_rows[sensor].q_ref_sensor
        if samples and isinstance(samples[0], SampleBlock):
            return SensorSamples([], q, concat_blocks(samples))
        return SensorSamples(samples, q)

    def take_rest(self) -> dict[str, list[Sample]]:
        """Per sensor, the samples taken (``hand_over``) that have no orientation yet (still learning the rate, or
        dropped after the newest row), in order; they are let go."""
        return {s: ss.take_rest() for s, ss in self.sensors.items()}

    def _hand_over_lead(self) -> None:
        """Make the freshest sensor the lead when the lead has lagged it by more than ``max_lag_s`` (module
        docstring): the poses go on at the new lead's times after the newest pose, never back in time."""
        newest = {s: p.last_t for s, p in self._pending.items()}
        freshest = max(self.rig.sensors, key=lambda s: newest[s])        # the first in rig order on a tie
        since = newest[self.lead] if np.isfinite(newest[self.lead]) else self._t_first
        if freshest == self.lead or not newest[freshest] - since > self.params.max_lag_s:
            return
        p = self._pending[freshest]
        # as another sensor it kept its last orientation at or before the newest pose, for the slerp: posed already
        p.keep_from(int(np.searchsorted(p.t, self._t_posed, side="right")))
        self.lead = freshest
        self.lead_changes.append((self._t_posed if np.isfinite(self._t_posed) else newest[freshest], freshest))

    def _pose(self, extra: dict) -> PoseFrame:
        lead = self._pending[self.lead]
        others = [s for s in self.rig.sensors if s != self.lead]
        n = 0
        if len(lead.t):
            limit = lead.t[-1] - self.params.max_lag_s
            covered = min((self._pending[s].t[-1] if len(self._pending[s].t) else -np.inf) for s in others)
            n = int(np.searchsorted(lead.t, max(covered, limit), side="right"))
        t = lead.t[:n]
        q, speed, err = {self.lead: lead.q[:n]}, {self.lead: lead.speed[:n]}, {self.lead: lead.err[:n]}
        motion = None
        if self.heading.plan.needs_motion() and n:
            motion = {s: self._pending[s].motion_at(t) for s in self.rig.sensors}
        slerped: list[tuple[str, tuple[np.ndarray, ...]]] = []
        for s in others:
            p = self._pending[s]
            if len(p.t):
                ends, speed[s], err[s], silent = p.ends_at(t)
                if len(ends) == 1:
                    q[s] = ends[0]
                else:
                    slerped.append((s, ends))
                self.held_poses += int(np.count_nonzero(t > p.t[-1])) + silent
            else:                 # nothing from it yet (or ever): its newest orientation, identity before any
                q_hold = self._newest.get(s, quat.IDENTITY)
                q[s], speed[s], err[s] = np.repeat(q_hold[None], n, axis=0), np.zeros(n), np.full(n, np.nan)
                self.held_poses += n
        if slerped:          # every sensor's slerp in one call (row by row the same arithmetic as one each)
            q_all = quat.slerp(*(np.concatenate([e[i] for _, e in slerped]) for i in range(3)))
            for i, (s, _) in enumerate(slerped):
                q[s] = q_all[i * n:(i + 1) * n]
        q = {self.lead: q[self.lead], **{s: q[s] for s in others}}      # the order they were filled in before
        extra["held_poses"] = self.held_poses
        shown = self._tared(q)
        if n and all(ss.estimator is not None for ss in self.sensors.values()):
            # every sensor has started: the joint heading on what is shown (after the tare)
            self.heading.settle({s: ss.cls.name for s, ss in self.sensors.items()})
            shown = self.heading.apply_causal(t, shown, _body_motion(self.rig, motion))
        if n:
            self._t_posed = float(t[-1])
            lead.keep_from(n)
            for s in others:     # keep the last orientation at or before the newest posed time, for the next slerp
                p = self._pending[s]
                if len(p.t):
                    p.keep_from(max(0, int(np.searchsorted(p.t, t[-1], side="right")) - 1))
        return _frame(self.rig, t, shown, speed, err, **extra)

    def statuses(self) -> tuple[SensorStatus, ...]:
        words = self.heading.body_status() if not self.single else {}
        body_of = {b.sensor: b.name for b in self.rig.bodies if b.sensor is not None}
        return tuple(self.sensors[s].status(getattr(self.sources[s], "status", None), words.get(body_of[s], ""))
                     for s in self.rig.sensors)

    def bias_changes(self) -> dict[str, list]:
        """Per sensor, the online bias changes so far (:class:`imurig.rig.estimate.bias.BiasChange`)."""
        return {s: list(ss.bias_tracker.changes) for s, ss in self.sensors.items() if ss.bias_tracker is not None}


def rig_sensor_batches(rig: Rig, blocks: Mapping[str, SampleBlock], params: StreamParams = StreamParams(),
                       setups: Mapping[str, SensorSetup] | None = None) -> dict[str, tuple[SensorRows, np.ndarray]]:
    """Every rig sensor's :func:`sensor_batch` (rows, kept row indices), each started as :class:`RigStream` starts
    it (:func:`rig_setup`: in its pose, calibrated by the rig file's tables, fed the magnetometer where the heading
    plan takes it; a 6D estimate turned to its pose's start heading)."""
    setups = dict(setups or {})
    stage = HeadingStage(rig, params.estimator, params.joint_heading)
    moving = {rig.body(b).sensor for j in stage.plan.joints if j.kind == "ball" for b in (j.parent, j.child)}
    out = {}
    for s in rig.sensors:
        setup = rig_setup(rig, s, params, setups.get(s, SensorSetup()), stage)
        rows, kept = sensor_batch(blocks[s], params, setup, s, keep_motion=s in moving)
        block = blocks[s]
        name = estimator_class(params.estimator, block.accel_m_s2 is not None).name
        fed_mag = bool(setup.use_mag and block.mag is not None and len(kept) and np.isfinite(block.mag[kept[0]]).all())
        turn = stage.start_turn(s, name, rows.q_ref_sensor[0], fed_mag) if len(rows) else None
        if turn is not None:
            rows = replace(rows, q_ref_sensor=quat.multiply(turn, rows.q_ref_sensor))
        out[s] = (rows, kept)
    return out


def _motion_on(rig: Rig, out: Mapping[str, tuple[SensorRows, np.ndarray]], to_host: Mapping[str, Callable],
               t: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """Per body whose rows carry their motion: its gyro (rad/s, bias removed) and accelerometer (m/s²) (N, 3) in
    its body frame at the pose times ``t`` (linear interpolation, as the stream's)."""
    motion = {}
    for s, (rows, _) in out.items():
        if rows.motion is not None:
            p = _Pending()
            p.add(np.asarray(to_host[s](rows.t_s), dtype=np.float64), rows)
            motion[s] = p.motion_at(t)
    return _body_motion(rig, motion) if motion else None


def pose_batch(rig: Rig, blocks: Mapping[str, SampleBlock], params: StreamParams = StreamParams(),
               setups: Mapping[str, SensorSetup] | None = None,
               to_host: Mapping[str, Callable] | None = None,
               batches: Mapping[str, tuple[SensorRows, np.ndarray]] | None = None) -> PoseFrame:
    """:class:`RigStream`'s poses for whole sample blocks at once (rig sensor id -> block): one sensor posed at every
    kept sample; several posed at every kept lead sample, the others slerped to it on the host time line
    (``to_host``, needed then), held at their ends and through a silence longer than ``params.max_lag_s``.
    ``batches``: :func:`rig_sensor_batches` of the same arguments when the caller has them already. ``status`` is
    empty."""
    out = batches if batches is not None else rig_sensor_batches(rig, blocks, params, setups)
    rows = {s: r for s, (r, _) in out.items()}
    lead = rig.sensors[0]
    lead_rows = out[lead][1]
    if len(rig.sensors) == 1:
        r = rows[lead]
        return _frame(rig, r.t_s, {lead: r.q_ref_sensor}, {lead: r.speed_rad_s}, {lead: r.error_rad},
                      lead_rows=lead_rows)
    if to_host is None:
        raise InputError("a rig of several sensors needs each device clock put on the host clock (to_host)",
                         param="to_host")
    t = np.asarray(to_host[lead](rows[lead].t_s), dtype=np.float64)
    q, speed, err = {lead: rows[lead].q_ref_sensor}, {lead: rows[lead].speed_rad_s}, {lead: rows[lead].error_rad}
    for s in rig.sensors[1:]:
        p = _Pending(params.max_lag_s)
        p.add(np.asarray(to_host[s](rows[s].t_s), dtype=np.float64), rows[s])
        q[s], speed[s], err[s], _ = p.at(t)
    q = joint_headed(rig, params, blocks, out, to_host, t, q)
    return _frame(rig, t, q, speed, err, lead_rows=lead_rows)


def joint_headed(rig: Rig, params: StreamParams, blocks: Mapping[str, SampleBlock],
                 out: Mapping[str, tuple[SensorRows, np.ndarray]], to_host: Mapping[str, Callable], t: np.ndarray,
                 q: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each sensor's orientations at the pose times ``t`` with the joint heading of ``params.joint_heading``
    (causal: the stream's filter over the whole run at once, the same per sample; offline: smoothed)."""
    if params.joint_heading == "off":
        return q
    stage = HeadingStage(rig, params.estimator, params.joint_heading)
    if not stage.plan.joints:
        return q
    stage.settle({s: estimator_class(params.estimator, blocks[s].accel_m_s2 is not None).name for s in rig.sensors})
    motion = _motion_on(rig, out, to_host, t) if stage.plan.needs_motion() else None
    if params.joint_heading == "offline":
        return stage.apply_offline(t, q, motion)
    return stage.apply_causal(t, q, motion)


__all__ = ["MAX_LAG_S", "PoseFrame", "RigStream", "SensorRows", "SensorSamples", "SensorSetup", "SensorStatus",
           "SensorStream",
           "StreamParams", "block_rate_hz", "pose_batch", "rig_pose", "rig_sensor_batches", "rig_setup",
           "sensor_batch", "start_in_pose", "tare_rotation",
           "warmup_rate_hz"]
