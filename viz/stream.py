"""Live orientation for the view: each sensor's causal streaming integrator and what the HUD shows about it.

The integrator is ``rig.integrate.StreamingIntegrator`` (default ``causal4``, the causal fourth-order method; the
view keeps no integrator of its own), fed block by block with the samples of one frame.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from drivers.sample import FLAG_GAP_BEFORE, Sample
from rig.integrate import DEFAULT_STREAMING_METHOD, StreamingIntegrator


@dataclass
class SensorTrack:
    """One sensor in the view: its integrator, newest orientation and the rates the HUD prints.

    ``method``, ``q0`` (4,) and ``bias_rad_s`` (3,) configure the integrator (body frame, rad/s).
    """

    sensor_id: str
    method: str = DEFAULT_STREAMING_METHOD
    q0: np.ndarray | None = None
    bias_rad_s: np.ndarray | None = None
    samples: int = 0
    t_first_s: float | None = None
    t_last_s: float | None = None
    last_rate_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _recent_t: deque = field(default_factory=lambda: deque(maxlen=512))

    def __post_init__(self) -> None:
        kwargs = {} if self.q0 is None else {"q0": self.q0}
        self.integrator = StreamingIntegrator(self.method, bias_rad_s=self.bias_rad_s, **kwargs)
        self._last_t = -np.inf

    def ingest(self, samples: list[Sample]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate this sensor's new samples: (t (K,) s, q_ref_body (K, 4), |ω| (K,) rad/s) at the kept ones
        (repeated, out-of-order and non-finite samples are dropped, and counted by the integrator)."""
        rows = [s for s in samples if s.gyro_rad_s is not None]
        if not rows:
            return np.zeros(0), np.zeros((0, 4)), np.zeros(0)
        t = np.fromiter((s.t_s for s in rows), dtype=np.float64, count=len(rows))
        w = np.array([s.gyro_rad_s for s in rows], dtype=np.float64)
        gap = np.fromiter((bool(s.flags & FLAG_GAP_BEFORE) for s in rows), dtype=bool, count=len(rows))
        q = self.integrator.update_block(t, w, gap_before=gap)
        # The integrator repeats the orientation on the rows it drops; keep the rows it took.
        running = np.maximum.accumulate(np.concatenate([[self._last_t], t]))
        keep = (t > running[:-1]) & np.isfinite(t) & np.all(np.isfinite(w), axis=1)
        self._last_t = float(running[-1]) if np.isfinite(running[-1]) else self._last_t
        t, w, q = t[keep], w[keep], q[keep]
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
        """Newest ``q_ref_body`` (4,)."""
        return self.integrator.q

    @property
    def gaps(self) -> int:
        return self.integrator.gaps

    @property
    def dropped(self) -> int:
        return self.integrator.dropped

    @property
    def sample_rate_hz(self) -> float:
        """Rate over the last ≤ 512 samples (device time), NaN before two samples."""
        if len(self._recent_t) < 2:
            return float("nan")
        span = self._recent_t[-1] - self._recent_t[0]
        return (len(self._recent_t) - 1) / span if span > 0 else float("nan")
