"""Orientation estimators behind one interface: our gyro integrator, and (as extras) vqf and imufusion.

``estimate(name, block, q0)`` returns ``q_ref_body`` (N, 4) at the block's sample times.
"""
from __future__ import annotations

import numpy as np

from drivers.sample import SampleBlock
from rig import quat
from rig.integrate import integrate

ESTIMATORS = ("gyro",)


def estimate(name: str, block: SampleBlock, q0: np.ndarray = quat.IDENTITY,
             bias_rad_s: np.ndarray | None = None) -> np.ndarray:
    """Orientation (N, 4) at every sample of ``block`` by estimator ``name`` (one of :data:`ESTIMATORS`)."""
    if name != "gyro":
        raise ValueError(f"unknown estimator {name!r}; expected one of {', '.join(ESTIMATORS)}")
    q, report = integrate(block.t_s, block.gyro_rad_s, q0=q0, bias_rad_s=bias_rad_s)
    if len(report.kept_indices) != len(block):
        out = np.full((len(block), 4), np.nan)
        out[report.kept_indices] = q
        return out
    return q
