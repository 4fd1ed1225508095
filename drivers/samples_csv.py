"""Decoded samples as CSV: ``t,gx,gy,gz[,ax,ay,az][,mx,my,mz]``, SI units (s, rad/s, m/s², mag as decoded)."""
from __future__ import annotations

import csv
from pathlib import Path
from typing import IO, Iterable

import numpy as np

from drivers.sample import Sample, SampleBlock
from imurig.errors import InputError

GYRO_COLUMNS = ("gx", "gy", "gz")
ACCEL_COLUMNS = ("ax", "ay", "az")
MAG_COLUMNS = ("mx", "my", "mz")


def write_samples_csv(out: IO[str], samples: Iterable[Sample]) -> int:
    """Write the gyro-bearing samples, one row each; accel/mag columns appear when any sample has them.

    Returns the number of rows written. Missing values in a present column are written empty.
    """
    rows = [s for s in samples if s.gyro_rad_s is not None]
    has_accel = any(s.accel_m_s2 is not None for s in rows)
    has_mag = any(s.mag is not None for s in rows)
    header = ["t", *GYRO_COLUMNS] + (list(ACCEL_COLUMNS) if has_accel else []) + (list(MAG_COLUMNS) if has_mag else [])
    out.write(",".join(header) + "\n")
    empty3 = ("", "", "")
    for s in rows:
        fields = [repr(s.t_s), *map(repr, s.gyro_rad_s)]
        if has_accel:
            fields += map(repr, s.accel_m_s2) if s.accel_m_s2 is not None else empty3
        if has_mag:
            fields += map(repr, s.mag) if s.mag is not None else empty3
        out.write(",".join(fields) + "\n")
    return len(rows)


def read_samples_csv(path: str | Path) -> SampleBlock:
    """Read a samples CSV into a :class:`SampleBlock`.

    Raises :class:`InputError` naming the file and the missing column, or the row with a value that is not a number.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such samples file")
    with open(path, newline="") as f:
        reader = csv.reader(f)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise InputError(f"{path}: empty file; expected a header t,gx,gy,gz[,ax,ay,az,mx,my,mz]") from None
        missing = [c for c in ("t", *GYRO_COLUMNS) if c not in header]
        if missing:
            raise InputError(f"{path}: missing column(s) {', '.join(missing)}; header is {','.join(header)}; "
                             f"expected t,gx,gy,gz[,ax,ay,az,mx,my,mz] in s, rad/s, m/s²")
        rows = []
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                rows.append([float(c) if c.strip() else np.nan for c in row])
            except ValueError:
                raise InputError(f"{path}:{line_no}: a value is not a number: {row}") from None
            if len(rows[-1]) != len(header):
                raise InputError(f"{path}:{line_no}: {len(rows[-1])} fields, header has {len(header)}")
    table = np.array(rows, dtype=np.float64).reshape(-1, len(header))
    col = {name: i for i, name in enumerate(header)}

    def cols(names):
        return table[:, [col[n] for n in names]] if all(n in col for n in names) else None

    t = table[:, col["t"]]
    gyro = cols(GYRO_COLUMNS)
    bad = ~np.isfinite(t) | ~np.isfinite(gyro).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0]) + 2
        raise InputError(f"{path}:{first}: t or gyro is empty or NaN in {int(bad.sum())} row(s); "
                         f"fix or drop those rows")
    return SampleBlock(t_s=t, gyro_rad_s=gyro, accel_m_s2=cols(ACCEL_COLUMNS), mag=cols(MAG_COLUMNS))
