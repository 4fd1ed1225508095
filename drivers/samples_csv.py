"""Decoded samples as CSV: ``t,gx,gy,gz[,ax,ay,az][,mx,my,mz]``, SI units (s, rad/s, m/s², mag as decoded)."""
from __future__ import annotations

import csv
from pathlib import Path
from typing import IO, Iterable

import numpy as np

from imurig.drivers.sample import Sample, SampleBlock
from imurig.errors import InputError

GYRO_COLUMNS = ("gx", "gy", "gz")
ACCEL_COLUMNS = ("ax", "ay", "az")
MAG_COLUMNS = ("mx", "my", "mz")



def data_rows(path, reader, n_fields: int):
    """``(line number, row)`` of each row of a ``csv.reader`` after its header, blank rows skipped; a row with
    other than ``n_fields`` fields (the header's) is an :class:`InputError` naming ``path`` and the line."""
    for row in reader:
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != n_fields:
            raise InputError(f"{path}:{reader.line_num}: {len(row)} fields, the header has {n_fields}")
        yield reader.line_num, row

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


#: a median step longer than this (s) is no sensor's or motion capture's rate (< 2 Hz): the times are not in s,
#: most likely ms (a 100 Hz stream in ms has a "step" of 10 s)
MAX_PLAUSIBLE_STEP_S = 0.5
#: header names of a time column in milliseconds, read as such (and said so)
MS_TIME_COLUMNS = ("t_ms", "time_ms")


def check_seconds(t_s: np.ndarray, where: str, column: str = "t", hint: str = "") -> None:
    """Raise :class:`InputError` (naming ``where`` and ``column``) when the times ``t_s`` cannot be seconds: their
    median step is longer than :data:`MAX_PLAUSIBLE_STEP_S` (they are most likely milliseconds). ``hint`` ends
    the message (another way the file may say ms)."""
    t = np.asarray(t_s, dtype=np.float64)
    t = t[np.isfinite(t)]
    if len(t) < 3:
        return
    step = float(np.median(np.abs(np.diff(t))))
    if step > MAX_PLAUSIBLE_STEP_S:
        raise InputError(f"{where}: column {column}: the median time step is {step:.6g} s ({1.0 / step:.3g} Hz), "
                         f"no sensor's rate: the times look like milliseconds; give {column} in s (divide by "
                         f"1000){hint}")


def check_csv_seconds(path: str | Path, t_s: np.ndarray) -> None:
    """:func:`check_seconds` for the times of a samples CSV ``path`` (nothing for another kind of file): what
    ``integrate`` and ``check`` call before taking the file as a sensor's stream."""
    if Path(path).suffix.lower() == ".csv" and Path(path).is_file() and is_samples_csv(path):
        check_seconds(t_s, str(path), hint=f", or name the column {MS_TIME_COLUMNS[0]}")


OPTIONAL_GROUPS = (ACCEL_COLUMNS, MAG_COLUMNS)
EXPECTED = "t,gx,gy,gz[,ax,ay,az][,mx,my,mz] in s, rad/s, m/s²"


def is_samples_csv(path: str | Path) -> bool:
    """True if the file's first line is a samples CSV header (it names ``t`` or ``t_ms``, ``gx``, ``gy`` and ``gz``)."""
    with open(path, "rb") as f:
        head = f.read(4096)
    line, newline, _ = head.partition(b"\n")
    if not newline and len(head) == 4096:
        return False                     # no line break in 4 kB: not a header, bytes
    try:
        fields = {c.strip() for c in line.decode("utf-8-sig").split(",")}
    except UnicodeDecodeError:
        return False
    return {*GYRO_COLUMNS} <= fields and ("t" in fields or any(c in fields for c in MS_TIME_COLUMNS))


def read_samples_csv(path: str | Path) -> SampleBlock:
    """Read a samples CSV (``t,gx,gy,gz[,ax,ay,az][,mx,my,mz]``, SI units, a header line) into a :class:`SampleBlock`.

    Columns may come in any order; other columns are ignored. A time column ``t_ms`` (or ``time_ms``) instead of
    ``t`` is read as milliseconds. The reader keeps any times (a round trip of what was written); the commands
    that take a samples CSV as a sensor's stream refuse times that cannot be seconds
    (:func:`check_csv_seconds`). An empty ``ax..mz`` cell is a missing value (NaN); ``t`` and the gyro must be
    finite numbers on every row. Raises :class:`InputError` naming the file, the line and the column of the
    first value that is not what is expected, or the missing column.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such samples file")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            return _read(path, csv.reader(f))
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text (UTF-8) samples CSV (byte {exc.start} cannot be decoded); "
                         f"expected {EXPECTED}") from None
    except csv.Error as exc:
        raise InputError(f"{path}: not a readable CSV ({exc}); expected {EXPECTED}") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _read(path: Path, reader) -> SampleBlock:
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise InputError(f"{path}: empty file; expected a header {EXPECTED}") from None
    notes: tuple[str, ...] = ()
    ms_column = next((c for c in MS_TIME_COLUMNS if c in header), None)
    if "t" not in header and ms_column is not None:
        header[header.index(ms_column)] = "t"
        notes = (f"{path}: column {ms_column} read as milliseconds",)
    missing = [c for c in ("t", *GYRO_COLUMNS) if c not in header]
    if missing:
        shown = ",".join(header)
        shown = shown if len(shown) <= 80 else shown[:77] + "..."
        raise InputError(f"{path}:1: missing column(s) {', '.join(missing)}; header is {shown!r}; expected {EXPECTED}")
    for group in OPTIONAL_GROUPS:
        present = [c for c in group if c in header]
        if present and len(present) < 3:
            absent = [c for c in group if c not in header]
            raise InputError(f"{path}:1: column(s) {', '.join(present)} without {', '.join(absent)}; "
                             f"give all three or none")
    wanted = ["t", *GYRO_COLUMNS] + [c for g in OPTIONAL_GROUPS for c in g if c in header]
    duplicated = sorted({c for c in wanted if header.count(c) > 1})
    if duplicated:
        raise InputError(f"{path}:1: column(s) {', '.join(duplicated)} appear more than once")
    index = [header.index(c) for c in wanted]
    required = 4
    rows: list[list[float]] = []
    for line, row in data_rows(path, reader, len(header)):
        values = []
        for k, i in enumerate(index):
            cell = row[i].strip()
            if not cell:
                if k < required:
                    raise InputError(f"{path}:{line}: column {wanted[k]} is empty; t and gyro are needed on "
                                     f"every row (fix or drop the row)")
                values.append(np.nan)
                continue
            try:
                value = float(cell)
            except ValueError:
                shown = cell if len(cell) <= 20 else cell[:17] + "..."
                raise InputError(f"{path}:{line}: column {wanted[k]}: {shown!r} is not a number") from None
            if k < required and not np.isfinite(value):
                raise InputError(f"{path}:{line}: column {wanted[k]} is {cell}; t and gyro must be finite "
                                 f"numbers (fix or drop the row)")
            values.append(value)
        rows.append(values)
    table = np.array(rows, dtype=np.float64).reshape(-1, len(wanted))
    if notes:
        table[:, 0] *= 1e-3

    def cols(names):
        return table[:, [wanted.index(n) for n in names]] if names[0] in wanted else None

    return SampleBlock(t_s=table[:, 0].copy(), gyro_rad_s=table[:, 1:4].copy(), accel_m_s2=cols(ACCEL_COLUMNS),
                       mag=cols(MAG_COLUMNS), notes=notes)
