"""Orientation series as CSV: ``t,qw,qx,qy,qz`` (s; unit quaternion q_ref_body, scalar first), optionally followed
by traced point positions ``NAME_x,NAME_y,NAME_z`` (m)."""
from __future__ import annotations

import csv
from pathlib import Path
from typing import IO

import numpy as np

from imurig.drivers.samples_csv import check_seconds, data_rows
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
    """Read ``t,qw,qx,qy,qz`` (other columns ignored); returns ``(t_s (N,), q (N, 4))``.

    ``nan`` or four empty quaternion cells are a gap (a NaN row). Raises :class:`InputError` naming the file, the
    line and the column for: a missing column, a ragged row, an empty or non-numeric cell, a header without rows,
    times that go back (unsorted or reversed: an orientation series is scored by time, so a jump back would pair
    the wrong rows); of rows repeating a time, the first is kept (``imurig integrate`` writes one row per input
    sample, a repeated sample time too), and times that are not seconds (see
    :func:`imurig.drivers.samples_csv.check_seconds`)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such orientation file")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            t, q = _read(path, csv.reader(f))
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text (UTF-8) orientation CSV (byte {exc.start} cannot be decoded); "
                         f"expected {EXPECTED}") from None
    except csv.Error as exc:
        raise InputError(f"{path}: not a readable CSV ({exc}); expected {EXPECTED}") from None
    check_seconds(t, str(path))
    return t, q


EXPECTED = "a header t,qw,qx,qy,qz (s; unit quaternion, scalar first) and one row per time"


def _read(path: Path, reader) -> tuple[np.ndarray, np.ndarray]:
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise InputError(f"{path}: empty file; expected {EXPECTED}") from None
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(f"{path}:1: missing column(s) {', '.join(missing)}; expected header t,qw,qx,qy,qz")
    idx = [header.index(c) for c in COLUMNS]
    t: list[float] = []
    q: list[list[float]] = []
    last_t, last_line = -np.inf, 0
    for line, row in data_rows(path, reader, len(header)):
        cells = [row[i].strip() for i in idx]
        if not cells[0]:
            raise InputError(f"{path}:{line}: column t is empty; every row needs its time in s")
        if not any(cells[1:]):
            cells[1:] = ["nan"] * 4          # four empty quaternion cells: a gap
        values = []
        for name, cell in zip(COLUMNS, cells):
            if not cell:
                raise InputError(f"{path}:{line}: column {name} is empty; give all four of qw,qx,qy,qz or none "
                                 f"(a gap)")
            try:
                values.append(float(cell))
            except ValueError:
                shown = cell if len(cell) <= 20 else cell[:17] + "..."
                raise InputError(f"{path}:{line}: column {name}: {shown!r} is not a number") from None
        if not np.isfinite(values[0]):
            raise InputError(f"{path}:{line}: column t is {cells[0]}; times must be finite numbers in s")
        if values[0] == last_t:
            continue           # a repeated time (imurig integrate keeps a repeated sample): its first row holds
        if not values[0] > last_t:
            raise InputError(f"{path}:{line}: column t: {cells[0]} s is earlier than {last_t:.9g} s on line "
                             f"{last_line}; the times of an orientation series must increase (sort the rows by t)")
        last_t, last_line = values[0], line
        t.append(values[0])
        q.append(values[1:])
    if not t:
        raise InputError(f"{path}: a header and no rows; expected {EXPECTED}")
    return np.array(t), np.array(q).reshape(-1, 4)
