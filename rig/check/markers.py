"""Optical marker trajectories from C3D (ezc3d), TRC and CSV files, in metres on the capture's own clock.

Every reader returns a :class:`MarkerData`: ``t_s`` (N,) s, ``names`` (M,), ``positions_m`` (N, M, 3) in the
lab frame of the motion-capture system, NaN where a marker was not seen. A marker file in millimetres is scaled
at the edge (the unit comes from the file where it says one, else from ``unit``).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imurig.drivers.samples_csv import check_seconds, data_rows
from imurig.errors import InputError

UNIT_SCALE_TO_M = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}
MARKER_SUFFIXES = (".c3d", ".trc", ".csv")


@dataclass(frozen=True)
class MarkerData:
    """Marker trajectories. ``positions_m`` (N, M, 3) in metres, lab frame; NaN rows where a marker is missing."""

    t_s: np.ndarray
    names: tuple[str, ...]
    positions_m: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        n, m = len(self.t_s), len(self.names)
        if self.positions_m.shape != (n, m, 3):
            raise ValueError(f"positions_m must have shape ({n}, {m}, 3), got {self.positions_m.shape}")

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t_s))) if len(self.t_s) > 1 else float("nan")

    def select(self, names: list[str] | tuple[str, ...] | None) -> "MarkerData":
        """The markers ``names`` in that order (all, in file order, when None).

        Raises :class:`InputError` naming the missing markers and the available ones.
        """
        if not names:
            return self
        idx = [self.index(n) for n in names]
        missing = [n for n, i in zip(names, idx) if i is None]
        if missing:
            raise InputError(f"{self.source}: no marker(s) {', '.join(missing)}; "
                             f"the file has {', '.join(self.names)}; choose them as markers A,B,C[,...]",
                             param="markers")
        return MarkerData(self.t_s, tuple(names), self.positions_m[:, idx], self.source)

    def index(self, name: str) -> int | None:
        """The column of marker ``name``: its exact label, else the one label that is ``name`` behind a subject
        prefix (``Subject:NAME``, as Vicon and Qualisys write them), else the one that matches ignoring case."""
        if name in self.names:
            return self.names.index(name)
        for match in (lambda label: label.rsplit(":", 1)[-1] == name,
                      lambda label: label.rsplit(":", 1)[-1].lower() == name.lower()):
            hits = [i for i, label in enumerate(self.names) if match(label)]
            if len(hits) == 1:
                return hits[0]
        return None


def _scale(unit: str, path: Path, option_unit: str | None) -> float:
    unit = (unit or option_unit or "m").strip().lower()
    if unit not in UNIT_SCALE_TO_M:
        raise InputError(f"{path}: marker unit {unit!r} not understood; expected one of "
                         f"{', '.join(UNIT_SCALE_TO_M)} (give marker_unit)", param="marker_unit")
    return UNIT_SCALE_TO_M[unit]


def read_c3d(path: str | Path) -> MarkerData:
    """Read the POINT data of a C3D file (ezc3d); the unit comes from ``POINT:UNITS`` (mm when absent)."""
    import ezc3d

    path = Path(path)
    try:
        c = ezc3d.c3d(str(path))
    except Exception as exc:   # ezc3d raises plain RuntimeError/IOError for anything it cannot parse
        raise InputError(f"{path}: not a readable C3D file ({exc})") from None
    point = c["parameters"]["POINT"]
    names = tuple(str(n).strip() for n in point["LABELS"]["value"])
    if not names:
        raise InputError(f"{path}: C3D file has no markers (POINT:LABELS is empty)")
    rate_hz = float(c["header"]["points"]["frame_rate"])
    if not rate_hz > 0:
        raise InputError(f"{path}: C3D file has no point rate (POINT:RATE)")
    units = point["UNITS"]["value"] if "UNITS" in point else []
    scale = _scale(units[0] if len(units) else "mm", path, None)
    pts = np.asarray(c["data"]["points"], dtype=np.float64)          # (4, M, N)
    positions = np.transpose(pts[:3], (2, 1, 0)) * scale               # (N, M, 3)
    # A marker not seen: NaN or a negative residual (and exactly (0, 0, 0), see read_markers).
    missing = ~np.isfinite(positions).all(axis=2)
    try:
        residuals = np.asarray(c["data"]["meta_points"]["residuals"], dtype=np.float64)[0].T   # (N, M)
        missing |= residuals < 0
    except (KeyError, IndexError, ValueError):
        pass
    positions[missing] = np.nan
    first = int(c["header"]["points"]["first_frame"])
    t_s = (first + np.arange(positions.shape[0])) / rate_hz
    return MarkerData(t_s, names, positions, str(path))


def read_trc(path: str | Path, unit: str | None = None) -> MarkerData:
    """Read a TRC file (OpenSim/Motion Analysis tab-separated; ``Frame#, Time, X1, Y1, Z1, …``)."""
    path = Path(path)
    with open(path, newline="") as f:
        lines = f.read().splitlines()
    if len(lines) < 6 or not lines[0].startswith("PathFileType"):
        raise InputError(f"{path}: not a TRC file (the first line should start with PathFileType)")
    keys = lines[1].split("\t")
    values = lines[2].split("\t")
    header = dict(zip((k.strip() for k in keys), (v.strip() for v in values)))
    scale = _scale(header.get("Units", ""), path, unit)
    label_row = lines[3].split("\t")
    names = tuple(n.strip() for n in label_row[2:] if n.strip())
    rows = []
    for line_no, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        fields = line.split("\t")
        try:
            rows.append([float(v) if v.strip() else np.nan for v in fields[:2 + 3 * len(names)]])
        except ValueError:
            raise InputError(f"{path}:{line_no}: a value is not a number") from None
        rows[-1] += [np.nan] * (2 + 3 * len(names) - len(rows[-1]))
    if not rows:
        raise InputError(f"{path}: TRC file has no frames")
    table = np.array(rows)
    check_seconds(table[:, 1], str(path), "Time")
    positions = table[:, 2:].reshape(len(table), len(names), 3) * scale
    return MarkerData(table[:, 1], names, positions, str(path))


def read_marker_csv(path: str | Path, unit: str | None = None) -> MarkerData:
    """Read ``t,<name>_x,<name>_y,<name>_z,…`` (t in s; positions in ``unit``, metres by default; empty = missing)."""
    path = Path(path)
    with open(path, newline="") as f:
        reader = csv.reader(f)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise InputError(f"{path}: empty file; expected a header t,<name>_x,<name>_y,<name>_z,...") from None
        rows = []
        for line_no, row in data_rows(path, reader, len(header)):
            values = []
            for name, cell in zip(header, row):
                try:
                    values.append(float(cell) if cell.strip() else np.nan)
                except ValueError:
                    shown = cell.strip() if len(cell.strip()) <= 20 else cell.strip()[:17] + "..."
                    raise InputError(f"{path}:{line_no}: column {name}: {shown!r} is not a number") from None
            if not np.isfinite(values[0]):
                raise InputError(f"{path}:{line_no}: column {header[0]} is empty or not finite; every frame needs "
                                 f"its time in s")
            rows.append(values)
    names = []
    for h in header[1:]:
        if h[-2:] in ("_x", "_y", "_z") and h[:-2] not in names:
            names.append(h[:-2])
    if not header or header[0] != "t" or not names:
        raise InputError(f"{path}: not a marker CSV; expected a header t,<name>_x,<name>_y,<name>_z,... "
                         f"(got {','.join(header[:6])})")
    col = {h: i for i, h in enumerate(header)}
    missing = [f"{n}_{a}" for n in names for a in "xyz" if f"{n}_{a}" not in col]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
    table = np.array(rows, dtype=np.float64).reshape(-1, len(header))
    check_seconds(table[:, 0], str(path))
    idx = [col[f"{n}_{a}"] for n in names for a in "xyz"]
    positions = table[:, idx].reshape(len(table), len(names), 3) * _scale("", path, unit)
    return MarkerData(table[:, 0], tuple(names), positions, str(path))


def is_marker_csv(path: str | Path) -> bool:
    """True if ``path`` is a CSV whose header looks like ``t,<name>_x,<name>_y,<name>_z,…``."""
    with open(path, newline="") as f:
        header = [h.strip() for h in f.readline().split(",")]
    return len(header) >= 4 and header[0] == "t" and header[1].endswith("_x")


def read_markers(path: str | Path, unit: str | None = None) -> MarkerData:
    """Read a C3D, TRC or marker CSV by its suffix. ``unit`` (``m``/``mm``) applies where the file names none."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such marker file")
    suffix = path.suffix.lower()
    if suffix == ".c3d":
        data = read_c3d(path)
    elif suffix == ".trc":
        data = read_trc(path, unit)
    elif suffix == ".csv":
        data = read_marker_csv(path, unit)
    else:
        raise InputError(f"{path}: not a marker file; expected {', '.join(MARKER_SUFFIXES)}")
    if len(data.t_s) < 2 or not np.all(np.diff(data.t_s) > 0):
        raise InputError(f"{path}: marker times must be at least 2 and strictly increasing")
    # Several exporters (C3D, TRC) write a marker they did not see as exactly (0, 0, 0): a gap, not a position.
    unseen = (data.positions_m == 0.0).all(axis=2)
    if unseen.any():
        positions = data.positions_m.copy()
        positions[unseen] = np.nan
        data = MarkerData(data.t_s, data.names, positions, data.source)
    return data
