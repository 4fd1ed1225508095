"""Orientation series as CSV: ``t,qw,qx,qy,qz`` (s; unit quaternion q_ref_body, scalar first)."""
from __future__ import annotations

from pathlib import Path
from typing import IO

import numpy as np

from imurig.errors import InputError

COLUMNS = ("t", "qw", "qx", "qy", "qz")


def write_orientation_csv(out: IO[str], t_s: np.ndarray, q_wxyz: np.ndarray) -> None:
    """Write one row per time: ``t,qw,qx,qy,qz`` with full float64 precision."""
    out.write(",".join(COLUMNS) + "\n")
    table = np.column_stack([t_s, q_wxyz])
    np.savetxt(out, table, delimiter=",", fmt="%.17g")


def read_orientation_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read ``t,qw,qx,qy,qz``; returns ``(t_s (N,), q (N, 4))``. Raises InputError naming the file and column."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such orientation file")
    with open(path) as f:
        header = [h.strip() for h in f.readline().strip().split(",")]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}; expected header t,qw,qx,qy,qz")
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    idx = [header.index(c) for c in COLUMNS]
    return table[:, idx[0]], table[:, idx[1:]]
