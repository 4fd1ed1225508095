"""Orientation series as CSV: ``t,qw,qx,qy,qz`` (s; unit quaternion q_ref_body, scalar first), optionally followed
by traced point positions ``NAME_x,NAME_y,NAME_z`` (m)."""
from __future__ import annotations

from pathlib import Path
from typing import IO

import numpy as np

from imurig.errors import InputError

COLUMNS = ("t", "qw", "qx", "qy", "qz")


def write_orientation_csv(out: IO[str], t_s: np.ndarray, q_wxyz: np.ndarray,
                          points_m: dict[str, np.ndarray] | None = None) -> None:
    """Write one row per time: ``t,qw,qx,qy,qz`` with full float64 precision (NaN rows where there is no
    orientation), then ``NAME_x,NAME_y,NAME_z`` (m, world frame) for each traced point in ``points_m`` ((N, 3))."""
    columns = list(COLUMNS)
    table = [np.asarray(t_s, dtype=np.float64)[:, None], np.asarray(q_wxyz, dtype=np.float64)]
    for name, path in (points_m or {}).items():
        columns += [f"{name}_x", f"{name}_y", f"{name}_z"]
        table.append(np.asarray(path, dtype=np.float64).reshape(-1, 3))
    out.write(",".join(columns) + "\n")
    np.savetxt(out, np.hstack(table), delimiter=",", fmt="%.17g")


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
