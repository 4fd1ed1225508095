"""The decoded sample: what every protocol decoder emits, in SI units and the sensor frame.

A :class:`Sample` is a small frozen value (tuples, not arrays, so that two samples compare equal field by field).
Batches for offline work are :class:`SampleBlock` (numpy arrays, one row per sample).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

# Flag bits of Sample.flags.
FLAG_GAP_BEFORE = 1 << 0   # samples are missing before this one (counter jump, reconnect)
FLAG_SATURATED = 1 << 1    # the device reports a clipped sensor
FLAG_HOST_TIME = 1 << 2    # t_s is the host receive time, not the device clock


@dataclass(frozen=True, slots=True)
class Sample:
    """One decoded IMU sample.

    Attributes
    ----------
    sensor_id : str
        Which sensor (port name or device id).
    t_s : float
        Time in s: the device clock where the protocol has one (unwrapped), else host receive time
        (then ``FLAG_HOST_TIME`` is set).
    gyro_rad_s : (3,) tuple or None
        Angular rate in the sensor frame, rad/s.
    accel_m_s2 : (3,) tuple or None
        Specific force in the sensor frame, m/s².
    mag : (3,) tuple or None
        Magnetic field in the sensor frame, in ``mag_unit``.
    mag_unit : str
        ``"uT"``, ``"gauss"`` or ``"au"`` (device-normalised arbitrary units); empty when ``mag`` is None.
    quat_wxyz : (4,) tuple or None
        The device's own orientation estimate ``q_ref_sensor`` (scalar first), when it sends one.
    delta_q_wxyz : (4,) tuple or None
        Device rotation increment over the interval ENDING at this sample (Xsens DeltaQ):
        ``q_ref_sensor(t_{k-1})⁻¹ ⊗ q_ref_sensor(t_k)``.
    delta_theta_rad : (3,) tuple or None
        Device angle increment (VectorNav DeltaTheta), rad, over the ``delta_t_s`` ending at this sample.
    delta_t_s : float or None
        Integration interval of ``delta_theta_rad``.
    counter : int or None
        Device packet/sample counter, unwrapped.
    flags : int
        ``FLAG_*`` bits.
    """

    sensor_id: str
    t_s: float
    gyro_rad_s: Vec3 | None = None
    accel_m_s2: Vec3 | None = None
    mag: Vec3 | None = None
    mag_unit: str = ""
    quat_wxyz: Quat | None = None
    delta_q_wxyz: Quat | None = None
    delta_theta_rad: Vec3 | None = None
    delta_t_s: float | None = None
    counter: int | None = None
    flags: int = 0


@dataclass(frozen=True)
class SampleBlock:
    """Many samples of one sensor as arrays (N rows), for batch work.

    ``t_s`` (N,) s; ``gyro_rad_s`` (N, 3) rad/s sensor frame; ``accel_m_s2`` (N, 3) m/s² or None;
    ``mag`` (N, 3) in ``mag_unit`` or None; ``delta_q_wxyz`` (N, 4) or None; ``flags`` (N,) int;
    ``delta_theta_rad`` (N, 3) rad, sensor frame, or None: the device's angle increment over the interval ending at
    each row (VectorNav DeltaTheta; the ``deltatheta`` integration method composes them).
    Missing values inside a present column are NaN. ``notes``: what the loader had to say (the decoder's health,
    a detected protocol, a recording that was cut), one line each, for a command to print.
    """

    t_s: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray | None = None
    mag: np.ndarray | None = None
    mag_unit: str = ""
    delta_q_wxyz: np.ndarray | None = None
    flags: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    sensor_id: str = ""
    notes: tuple[str, ...] = ()
    delta_theta_rad: np.ndarray | None = None
    #: the device counter of each row (N,) int64, unwrapped, or None (some sample had none)
    counter: np.ndarray | None = None
    #: the device's own orientation estimate (N, 4) ``q_ref_sensor`` scalar first, or None
    quat_wxyz: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if self.gyro_rad_s.shape != (n, 3):
            raise ValueError(f"gyro_rad_s must have shape ({n}, 3), got {self.gyro_rad_s.shape}")
        for name in ("accel_m_s2", "mag", "delta_theta_rad"):
            arr = getattr(self, name)
            if arr is not None and arr.shape != (n, 3):
                raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")
        if len(self.flags) != n:
            object.__setattr__(self, "flags", np.zeros(n, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.t_s)

    def rows(self, start, stop: int | None = None) -> "SampleBlock":
        """The samples ``start:stop`` as a block of their own (views of these arrays, same sensor and notes); or,
        with ``start`` an index array, a mask or a slice, those rows (copies for an index array or mask)."""
        cut = slice(start, stop) if isinstance(start, (int, np.integer)) or start is None else start

        def part(a):
            return None if a is None else a[cut]

        return SampleBlock(t_s=self.t_s[cut], gyro_rad_s=self.gyro_rad_s[cut], accel_m_s2=part(self.accel_m_s2),
                           mag=part(self.mag), mag_unit=self.mag_unit, delta_q_wxyz=part(self.delta_q_wxyz),
                           flags=self.flags[cut], sensor_id=self.sensor_id, notes=self.notes,
                           delta_theta_rad=part(self.delta_theta_rad), counter=part(self.counter),
                           quat_wxyz=part(self.quat_wxyz))


_BLOCK_DEFAULTS: dict | None = None


def trusted_block(**columns) -> SampleBlock:
    """A :class:`SampleBlock` of ``columns`` that are already what its constructor checks for (numpy arrays of N rows
    and the right widths, ``flags`` (N,) int64 given): a decoder's own, made once per read, without the
    constructor's checks and frozen-field writes (a quarter of its cost). The same value as
    ``SampleBlock(**columns)``."""
    global _BLOCK_DEFAULTS
    if _BLOCK_DEFAULTS is None:
        import dataclasses

        _BLOCK_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SampleBlock)
                           if f.default is not dataclasses.MISSING}
    block = object.__new__(SampleBlock)
    values = block.__dict__
    values.update(_BLOCK_DEFAULTS)
    values.update(columns)
    return block


def _column(values: list, width: int) -> np.ndarray | None:
    """One field of the samples as an (N, width) array, NaN where a sample lacks it; None when all do."""
    for v in values:
        if v is None:                        # by identity: a field may be a numpy row
            if all(v is None for v in values):
                return None
            empty = (math.nan,) * width
            values = [empty if v is None else v for v in values]
            break
    return np.array(values, dtype=np.float64).reshape(len(values), width)


def samples_to_block(samples: Iterable[Sample]) -> SampleBlock:
    """Stack the gyro-bearing samples of one sensor into a :class:`SampleBlock` (samples without gyro are left out).

    One pass per field, no per-sample arrays: the live stream calls it on every read's samples."""
    rows = [s for s in samples if s.gyro_rad_s is not None]
    n = len(rows)
    sensor_id = rows[0].sensor_id if n else ""
    for s in rows:
        if s.sensor_id != sensor_id:
            raise ValueError(f"samples_to_block takes one sensor, got {sorted({s.sensor_id for s in rows})}")
    mag = _column([s.mag for s in rows], 3)
    mag_units = {s.mag_unit for s in rows if s.mag is not None} if mag is not None else ()
    return SampleBlock(
        t_s=np.fromiter((s.t_s for s in rows), dtype=np.float64, count=n),
        gyro_rad_s=np.array([s.gyro_rad_s for s in rows], dtype=np.float64).reshape(n, 3),
        accel_m_s2=_column([s.accel_m_s2 for s in rows], 3),
        mag=mag,
        mag_unit=next(iter(mag_units)) if len(mag_units) == 1 else "",
        delta_q_wxyz=_column([s.delta_q_wxyz for s in rows], 4),
        flags=np.fromiter((s.flags for s in rows), dtype=np.int64, count=n),
        sensor_id=sensor_id,
        delta_theta_rad=_column([s.delta_theta_rad for s in rows], 3),
        counter=None if any(s.counter is None for s in rows) else
        np.fromiter((s.counter for s in rows), dtype=np.int64, count=n),
        quat_wxyz=_column([s.quat_wxyz for s in rows], 4),
    )


def _rows_of(a: np.ndarray | None, n: int, complete: bool) -> list:
    """An (N, W) column as N tuples of floats (None rows for NaN rows, a sample that lacks the field, unless
    ``complete``), or N Nones."""
    if a is None:
        return [None] * n
    rows = list(map(tuple, a.tolist()))
    if complete:
        return rows
    missing = np.isnan(a).any(axis=1)
    if missing.any():
        for i in np.flatnonzero(missing).tolist():
            rows[i] = None
    return rows


def block_to_samples(block: SampleBlock, complete: bool = False) -> list[Sample]:
    """The :class:`Sample` of each row of ``block``: the inverse of :func:`samples_to_block` for gyro-bearing samples
    (a NaN row of accel, mag, quat or increment is a sample without that field, unless ``complete``: every sample
    has each column present, NaN values and all, as a decoder's run of frames of one layout; ``delta_t_s`` is not a
    column)."""
    n = len(block)
    sensor_id = block.sensor_id
    counters = [None] * n if block.counter is None else block.counter.tolist()
    mags = _rows_of(block.mag, n, complete)
    unit = block.mag_unit
    return [Sample(sensor_id, t, g, a, m, unit if m is not None else "", q, dq, dth, None, c, f)
            for t, g, a, m, q, dq, dth, c, f in zip(
                block.t_s.tolist(), map(tuple, block.gyro_rad_s.tolist()), _rows_of(block.accel_m_s2, n, complete),
                mags,
                _rows_of(block.quat_wxyz, n, complete), _rows_of(block.delta_q_wxyz, n, complete),
                _rows_of(block.delta_theta_rad, n, complete),
                counters, block.flags.tolist())]


def concat_blocks(blocks: list[SampleBlock]) -> SampleBlock:
    """The rows of several blocks of one sensor, in order, as one block (a column absent from some is NaN there;
    the counter is kept only when every block has it)."""
    if len(blocks) == 1:
        return blocks[0]
    lengths = [len(b) for b in blocks]

    def cat(name: str, width: int):
        cols = [getattr(b, name) for b in blocks]
        if all(c is None for c in cols):
            return None
        return np.vstack([np.full((k, width), np.nan) if c is None else c for c, k in zip(cols, lengths)])

    first = blocks[0]
    units = {b.mag_unit for b in blocks if b.mag is not None}
    counters = [b.counter for b in blocks]
    return SampleBlock(
        t_s=np.concatenate([b.t_s for b in blocks]), gyro_rad_s=np.vstack([b.gyro_rad_s for b in blocks]),
        accel_m_s2=cat("accel_m_s2", 3), mag=cat("mag", 3), mag_unit=next(iter(units)) if len(units) == 1 else "",
        delta_q_wxyz=cat("delta_q_wxyz", 4), flags=np.concatenate([b.flags for b in blocks]),
        sensor_id=first.sensor_id, notes=first.notes, delta_theta_rad=cat("delta_theta_rad", 3),
        counter=None if any(c is None for c in counters) else np.concatenate(counters),
        quat_wxyz=cat("quat_wxyz", 4))


class SampleParts:
    """The samples of one read as a decoder that decodes runs of frames at once returns them: in order, each part a
    :class:`Sample` or a :class:`SampleBlock` (a run of gyro-bearing samples). Reads like a list of samples
    (``len`` counts samples, indexing and iteration give :class:`Sample` values, made on demand), so a consumer
    written for lists keeps working; :meth:`block` gives them as one block without making a sample each. Its blocks
    are complete (:func:`block_to_samples`): a NaN in them is a value the device sent."""

    __slots__ = ("parts", "_n")

    def __init__(self, parts: list, n: int | None = None) -> None:
        self.parts = parts
        self._n = sum(len(p) if isinstance(p, SampleBlock) else 1 for p in parts) if n is None else n

    def __len__(self) -> int:
        return self._n

    def __bool__(self) -> bool:
        return self._n > 0

    def samples(self) -> list[Sample]:
        """Every sample, as :class:`Sample` values."""
        out: list[Sample] = []
        for p in self.parts:
            if isinstance(p, SampleBlock):
                out += block_to_samples(p, complete=True)
            else:
                out.append(p)
        return out

    def __iter__(self):
        return iter(self.samples())

    def __getitem__(self, i):
        if isinstance(i, slice):
            return self.samples()[i]
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError("sample index out of range")
        for p in self.parts:
            k = len(p) if isinstance(p, SampleBlock) else 1
            if i < k:
                return block_to_samples(p.rows(i, i + 1), complete=True)[0] if isinstance(p, SampleBlock) else p
            i -= k
        raise IndexError("sample index out of range")

    def last_t_s(self) -> float:
        """The newest sample's time (s)."""
        p = self.parts[-1]
        return float(p.t_s[-1]) if isinstance(p, SampleBlock) else p.t_s

    def block(self) -> SampleBlock:
        """The gyro-bearing samples as one :class:`SampleBlock` (samples without a gyro are left out, as
        :func:`samples_to_block` does)."""
        blocks, run = [], []
        for p in self.parts:
            if isinstance(p, SampleBlock):
                if run:
                    blocks.append(samples_to_block(run))
                    run = []
                blocks.append(p)
            elif p.gyro_rad_s is not None:
                run.append(p)
        if run:
            blocks.append(samples_to_block(run))
        blocks = [b for b in blocks if len(b)]
        return concat_blocks(blocks) if blocks else samples_to_block([])
