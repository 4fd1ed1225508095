"""Live orientation for the view: a causal streaming step per sensor, and what the HUD shows about each sensor.

The integrator is ``rig.integrate.StreamingIntegrator`` when the rig part provides it; until then
:class:`ZohStream`, the causal twin of ``rig.integrate.integrate_zoh`` (a split batch equals the whole batch).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from drivers.sample import FLAG_GAP_BEFORE, Sample
from rig import quat
from rig.integrate import GAP_FACTOR, prefix_product


class ZohStream:
    """Zero-order-hold integration block by block: ``q_{k+1} = q_k ⊗ exp(ω_k·Δt_k / 2)``.

    ``q0`` (4,) ``q_ref_body`` at the first sample; ``bias_rad_s`` (3,) subtracted from every rate (body frame).
    A step longer than ``GAP_FACTOR`` × the nominal step is counted in ``gaps`` (and still held across, as the
    batch integrator does); samples not later than the previous one are dropped and counted.
    """

    def __init__(self, q0: np.ndarray = quat.IDENTITY, bias_rad_s: np.ndarray | None = None):
        self.q = quat.normalize(np.asarray(q0, dtype=np.float64))
        self.bias_rad_s = np.zeros(3) if bias_rad_s is None else np.asarray(bias_rad_s, dtype=np.float64)
        self.last_t: float | None = None
        self.last_w = np.zeros(3)
        self.nominal_dt_s = float("nan")
        self.gaps = 0
        self.dropped = 0

    def update_block(self, t_s: np.ndarray, gyro_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Orientations (K, 4) at the kept sample times and the kept mask (N,) of this block (s, rad/s body)."""
        t = np.asarray(t_s, dtype=np.float64)
        w = np.asarray(gyro_rad_s, dtype=np.float64) - self.bias_rad_s
        prev = -np.inf if self.last_t is None else self.last_t
        keep = t > np.maximum.accumulate(np.concatenate([[prev], t[:-1]]))
        self.dropped += int((~keep).sum())
        t, w = t[keep], w[keep]
        if len(t) == 0:
            return np.zeros((0, 4)), keep
        if self.last_t is None:
            t_all, w_all, q_start = t, w, self.q
            out_first = True
        else:
            t_all = np.concatenate([[self.last_t], t])
            w_all = np.concatenate([self.last_w[None], w])
            q_start, out_first = self.q, False
        dt = np.diff(t_all)
        if len(dt) and not np.isfinite(self.nominal_dt_s):
            self.nominal_dt_s = float(np.median(dt))
        if np.isfinite(self.nominal_dt_s):
            self.gaps += int((dt > GAP_FACTOR * self.nominal_dt_s).sum())
        q = np.empty((len(t_all), 4))
        q[0] = q_start
        if len(dt):
            dq = quat.from_rotvec(w_all[:-1] * dt[:, None])
            q[1:] = quat.normalize(quat.multiply(q_start, prefix_product(dq)))
        self.q = q[-1]
        self.last_t = float(t_all[-1])
        self.last_w = w_all[-1]
        return (q if out_first else q[1:]), keep


def make_integrator(q0: np.ndarray = quat.IDENTITY, bias_rad_s: np.ndarray | None = None) -> ZohStream:
    """The streaming integrator the view uses (see the module docstring)."""
    return ZohStream(q0=q0, bias_rad_s=bias_rad_s)


@dataclass
class SensorTrack:
    """One sensor in the view: its integrator, newest orientation and the rates the HUD prints."""

    sensor_id: str
    integrator: ZohStream = field(default_factory=make_integrator)
    samples: int = 0
    flagged_gaps: int = 0
    t_first_s: float | None = None
    t_last_s: float | None = None
    _recent_t: deque = field(default_factory=lambda: deque(maxlen=512))
    last_rate_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def ingest(self, samples: list[Sample]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate this sensor's new samples: (t (K,), q (K, 4), |ω| (K,) rad/s) at the kept ones."""
        rows = [s for s in samples if s.gyro_rad_s is not None]
        if not rows:
            return np.zeros(0), np.zeros((0, 4)), np.zeros(0)
        t = np.fromiter((s.t_s for s in rows), dtype=np.float64, count=len(rows))
        w = np.array([s.gyro_rad_s for s in rows], dtype=np.float64)
        self.flagged_gaps += sum(1 for s in rows if s.flags & FLAG_GAP_BEFORE)
        q, keep = self.integrator.update_block(t, w)
        t, w = t[keep], w[keep]
        if len(t):
            if self.t_first_s is None:
                self.t_first_s = float(t[0])
            self.t_last_s = float(t[-1])
            self.samples += len(t)
            self._recent_t.extend(t[-512:].tolist())
            self.last_rate_rad_s = w[-1]
        return t, q, np.linalg.norm(w, axis=1)

    @property
    def q(self) -> np.ndarray:
        return self.integrator.q

    @property
    def sample_rate_hz(self) -> float:
        """Rate over the last ≤ 512 samples (device time), NaN before two samples."""
        if len(self._recent_t) < 2:
            return float("nan")
        span = self._recent_t[-1] - self._recent_t[0]
        return (len(self._recent_t) - 1) / span if span > 0 else float("nan")
