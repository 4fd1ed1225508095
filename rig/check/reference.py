"""The reference an accuracy check scores against: an orientation ``q_lab_body`` over time, from one of three kinds
of file.

- ``markers``: optical markers (C3D, TRC, marker CSV) turned into the technical frame of their cluster
  (``rig.check.technical_frames``); ``body`` is the cluster, the lab is the motion-capture system's frame.
- ``orientation``: an orientation CSV ``t,qw,qx,qy,qz`` of the reference's own body.
- ``broad``: a BROAD trial's ``opt_quat`` (``q_ENU_imu``), already synchronised with the IMU and aligned to it by
  its authors, with their ``movement`` mask.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imurig import quat
from imurig.drivers.samples_csv import check_seconds, data_rows
from imurig.errors import InputError

REFERENCE_KINDS = ("markers", "orientation", "broad")
#: a marker reference needs this share of frames with at least three markers visible
MIN_VISIBLE_SHARE = 0.5
#: a marker frame whose cluster residual is beyond both of these is an outlier, dropped (a marker swapped,
#: jumping or corrupt: one flipped byte in a C3D gave 483 mm; a real cluster fits to about a millimetre)
OUTLIER_MIN_RESIDUAL_M = 0.01
OUTLIER_MEDIAN_FACTOR = 10.0


@dataclass(frozen=True)
class Reference:
    """Reference orientation ``q_lab_body`` (N, 4) at ``t_s`` (N,) s on the reference clock, NaN in gaps.

    ``kind`` is one of :data:`REFERENCE_KINDS`; ``body`` is the marker cluster, the reference's own body, or
    (BROAD) the IMU itself. ``movement`` (N,) bool: the samples to score, when the file says. ``given_alignment``:
    synchronised with the IMU and aligned to it by its authors. ``marker_residual_m`` (N,): RMS distance of the
    visible markers to the fitted cluster, m (NaN where a frame was dropped). ``notes``: what the loader had to
    say (marker frames dropped as outliers), for the user.
    """

    kind: str
    path: Path
    t_s: np.ndarray
    q_lab_body: np.ndarray
    movement: np.ndarray | None = None
    given_alignment: bool = False
    marker_residual_m: np.ndarray | None = None
    notes: tuple[str, ...] = ()


def load_reference(path: str | Path, markers: tuple[str, ...] | list[str] | None = None,
                   marker_unit: str | None = None, static_s: tuple[float, float] | None = None) -> Reference:
    """Read a reference by kind: a BROAD HDF5, an orientation CSV, or markers (C3D/TRC/CSV).

    Parameters
    ----------
    markers : the cluster's markers in order, the first three define its frame (default: all of the file).
    marker_unit : ``m`` or ``mm``, for a marker CSV (or TRC) that does not say.
    static_s : ``(t0, t1)`` s on the reference clock: the window to take the cluster geometry from (default:
        every frame where all the markers are visible).

    Raises :class:`InputError` naming the file and what is wrong with it.
    """
    from imurig.rig.check.markers import is_marker_csv, read_markers

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such reference file")
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        from imurig.rig.check.recorded_reference import has_recorded_reference, recorded_reference

        if not has_recorded_reference(path):
            raise InputError(f"{path}: this recording holds no reference frames (/reference/frames: a session "
                             f"records them with --reference qtm://... or natnet://...); give a reference file")
        return recorded_reference(path, markers, static_s)
    if suffix in (".hdf5", ".h5"):
        from imurig.drivers.broad import is_broad, read_broad

        if not is_broad(path):
            raise InputError(f"{path}: HDF5 reference is not a BROAD trial (needs opt_quat, movement, …)")
        trial = read_broad(path)
        return Reference("broad", path, trial.t_s, trial.opt_quat, trial.movement, given_alignment=True)
    if suffix == ".csv" and not is_marker_csv(path):
        from imurig.rig.check.orientation_csv import read_orientation_csv

        with open(path) as f:
            header = f.readline().strip()
        if not header.startswith("t,") or "qw" not in header:
            raise InputError(f"{path}: not a reference file: expected an orientation CSV (t,qw,qx,qy,qz) or a "
                             f"marker CSV (t,<name>_x,<name>_y,<name>_z,...); header is {header[:60]!r}")
        t, q = read_orientation_csv(path)
        return Reference("orientation", path, t, quat.normalize(q))
    if suffix not in (".c3d", ".trc", ".csv"):
        raise InputError(f"{path}: not a reference file; expected markers (.c3d, .trc, .csv), an orientation "
                         f"CSV or a BROAD .hdf5")
    data = read_markers(path, marker_unit).select(list(markers) if markers else None)
    return marker_reference(data, path, static_s)


def marker_reference(data, path: str | Path, static_s: tuple[float, float] | None = None,
                     label: str = "") -> Reference:
    """The ``markers`` reference of one cluster: ``data`` (:class:`imurig.rig.check.markers.MarkerData`, its markers in
    order, the first three defining the frame) fitted in every frame. ``label`` names the cluster in errors (a
    rig's body)."""
    from imurig.rig.check.technical_frames import cluster_geometry, fit_cluster

    path = Path(path)
    who = f"{path}: {label}" if label else f"{path}"
    if len(data.names) < 3:
        raise InputError(f"{who}: a technical frame needs at least 3 markers, got {len(data.names)} "
                         f"({', '.join(data.names)})", param="markers")
    geometry = None
    if static_s is not None:
        window = (data.t_s >= static_s[0]) & (data.t_s <= static_s[1])
        if not window.any():
            raise InputError(f"{who}: static window {static_s[0]:g},{static_s[1]:g} s holds no marker frame; the "
                             f"capture spans {data.t_s[0]:.6g}–{data.t_s[-1]:.6g} s", param="static_s")
        geometry = cluster_geometry(data.positions_m, window)
    try:
        fit = fit_cluster(data.positions_m, geometry)
    except InputError as exc:
        raise InputError(f"{who}: {exc}", param=exc.param) from None
    q, residual = fit.q_lab_cluster.copy(), fit.residual_rms_m.copy()
    notes: tuple[str, ...] = ()
    finite = np.isfinite(residual)
    if finite.any():
        limit = max(OUTLIER_MIN_RESIDUAL_M, OUTLIER_MEDIAN_FACTOR * float(np.median(residual[finite])))
        with np.errstate(invalid="ignore"):
            outlier = residual > limit
        if outlier.any():
            worst = int(np.nanargmax(np.where(outlier, residual, np.nan)))
            notes = (f"{who}: {int(outlier.sum())} of {len(residual)} marker frames dropped as outliers (cluster "
                     f"residual above {limit * 1e3:.3g} mm, worst {residual[worst] * 1e3:.0f} mm at "
                     f"{data.t_s[worst]:.3f} s: a marker swapped, jumping or corrupt)",)
            q[outlier] = np.nan
            residual[outlier] = np.nan
    valid = np.isfinite(q[:, 0])
    if valid.mean() < MIN_VISIBLE_SHARE:
        raise InputError(f"{who}: too few visible markers: only {valid.sum()} of {len(valid)} frames have at "
                         f"least 3 of {', '.join(data.names)} visible (need half); check the markers chosen",
                         param="markers")
    return Reference("markers", path, data.t_s, q, marker_residual_m=residual, notes=notes)


def read_orientation_table(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A reference CSV of several bodies: a ``t`` column (s) and, per body, ``NAME_qw, NAME_qx, NAME_qy, NAME_qz``
    (unit quaternions ``q_lab_body``; empty cells are gaps). Returns ``(t_s (N,), {NAME: (N, 4)})``.

    Raises :class:`InputError` naming the file, the line and the column for a ragged row, an empty ``t`` or a cell
    that is not a number, a header without rows, times that do not increase, and times that are not seconds."""
    import csv

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such reference file")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            header = [h.strip() for h in next(reader, [])]
            if "t" not in header:
                raise InputError(f"{path}: a reference CSV needs a 't' column (s) and NAME_qw,NAME_qx,NAME_qy,"
                                 f"NAME_qz per body; header is {','.join(header[:8])}")
            it = header.index("t")
            rows: list[list[float]] = []
            last_t, last_line = -np.inf, 0
            for line, row in data_rows(path, reader, len(header)):
                values = []
                for name, cell in zip(header, row):
                    cell = cell.strip()
                    try:
                        values.append(float(cell) if cell else np.nan)
                    except ValueError:
                        shown = cell if len(cell) <= 20 else cell[:17] + "..."
                        raise InputError(f"{path}:{line}: column {name}: {shown!r} is not a number") from None
                if not np.isfinite(values[it]):
                    raise InputError(f"{path}:{line}: column t is empty or not finite; every row needs its time "
                                     f"in s")
                if not values[it] > last_t:
                    raise InputError(f"{path}:{line}: column t: {values[it]:.9g} s is not later than "
                                     f"{last_t:.9g} s on line {last_line}; the times of a reference must increase "
                                     f"(sort the rows by t, drop repeated ones)")
                last_t, last_line = values[it], line
                rows.append(values)
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text (UTF-8) reference CSV (byte {exc.start} cannot be decoded)") from None
    if not rows:
        raise InputError(f"{path}: a header and no rows; expected t,NAME_qw,NAME_qx,NAME_qy,NAME_qz,... per time")
    table = np.array(rows, dtype=np.float64)
    names = [h[:-3] for h in header if h.endswith("_qw")]
    col = {h: i for i, h in enumerate(header)}
    out = {}
    for n in names:
        missing = [f"{n}_{c}" for c in ("qx", "qy", "qz") if f"{n}_{c}" not in col]
        if missing:
            raise InputError(f"{path}: body {n!r} has {n}_qw but no {', '.join(missing)}")
        out[n] = quat.normalize(table[:, [col[f"{n}_{c}"] for c in ("qw", "qx", "qy", "qz")]])
    check_seconds(table[:, it], str(path))
    return table[:, it], out


def reference_for(imu_path: str | Path, reference: str | Path | None = None) -> Path:
    """The reference to score ``imu_path`` against: ``reference`` when given; else the IMU file itself when it is
    a BROAD trial (which holds its own reference) or a recording that holds reference frames (``/reference/frames``,
    ``rig.check.recorded_reference``). Raises :class:`InputError` (``param="reference"``) otherwise."""
    if reference:
        return Path(reference)
    imu = Path(imu_path)
    if imu.suffix.lower() in (".hdf5", ".h5"):
        return imu
    if imu.suffix.lower() == ".mcap":
        from imurig.rig.check.recorded_reference import has_recorded_reference

        if has_recorded_reference(imu):          # a session recorded the mocap beside the IMU
            return imu
    raise InputError(f"{imu}: give a reference (markers, orientation CSV or BROAD HDF5)", param="reference")


def read_estimate(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """An orientation series to score instead of estimating: ``(t_s (N,) on the IMU clock, q (N, 4) unit)``."""
    from imurig.rig.check.orientation_csv import read_orientation_csv

    t, q = read_orientation_csv(path)
    return t, quat.normalize(q)
