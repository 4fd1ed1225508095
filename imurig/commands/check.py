"""``imurig check IMU... [--reference REF] -o OUTDIR``: score orientation against optical markers or a reference.

The flow: IMU samples (recording, samples CSV or BROAD HDF5) and a reference (C3D/TRC/CSV markers -> technical
frames, an orientation CSV, or BROAD ``opt_quat``) -> time offset from the angular-speed norms -> sensor-to-cluster
rotation (Wahba) -> each estimator started at (gyro-only) or aligned to (others) the reference -> BROAD error
metrics over the movement samples -> ``metrics.json``, plots, a ribbon coloured by error, ``report.html``.
"""
from __future__ import annotations

import csv
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.sample import SampleBlock
from imurig.errors import InputError
from rig import quat

IMU_SUFFIXES = (".hdf5", ".h5", ".mcap", ".csv")
GYRO_ONLY_PREFIX = "gyro"    # estimators named gyro* use no accel/mag: started at the reference's orientation
SUMMARY_KEYS = ("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg", "max_total_deg",
                "drift_deg_per_min", "samples_scored")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "check", help="score orientation against optical markers or a reference (metrics.json, plots, report)",
        description="Score IMU orientation against a reference: optical markers (C3D, TRC, CSV), a reference "
                    "orientation CSV (t,qw,qx,qy,qz) or a BROAD trial. Finds the time offset, the "
                    "sensor-to-cluster rotation and the reference alignment, then the BROAD error metrics.")
    p.add_argument("imu", nargs="+", metavar="IMU",
                   help="recording (.mcap), samples CSV, BROAD HDF5, or a folder of them (several: summary.csv)")
    p.add_argument("--reference", "-r", metavar="REF",
                   help="C3D/TRC/CSV markers, orientation CSV or BROAD HDF5 (default: the IMU file itself if BROAD)")
    p.add_argument("--markers", metavar="A,B,C[,...]",
                   help="cluster markers in order; the first three define the cluster frame (default: all)")
    p.add_argument("--static", metavar="T0,T1",
                   help="reference-clock window (s) to take the cluster geometry from (default: every frame "
                        "where all the markers are visible)")
    p.add_argument("--marker-unit", choices=("m", "mm"), default=None,
                   help="unit of a marker CSV (and of a TRC without one); default m")
    p.add_argument("--lab-up", choices=("x", "y", "z"), default="z",
                   help="up axis of the marker lab frame, for heading and inclination (default z; BROAD is ENU)")
    p.add_argument("--estimator", nargs="+", default=None, metavar="NAME",
                   help="estimators to score side by side: gyro, vqf, fusion (those installed; default: every "
                        "one the input can feed)")
    p.add_argument("--estimate", metavar="ORIENT.csv",
                   help="score this orientation series (t,qw,qx,qy,qz on the IMU clock) instead of estimating")
    p.add_argument("--bias", default="auto", metavar="SPEC",
                   help="gyro bias subtracted before estimating: auto (first rest phase; none if there is no "
                        "rest), none, X,Y,Z in rad/s, or rest:T0,T1 in s (default auto)")
    p.add_argument("--protocol", help="wire protocol of a raw capture or a recording that does not name one")
    p.add_argument("--max-lag", type=float, default=2.0, metavar="S",
                   help="time offsets searched within ±S seconds (default 2)")
    p.add_argument("--time-offset", type=float, default=0.0, metavar="S",
                   help="coarse time (s) added to the IMU times before the search (when the clocks differ by "
                        "more than --max-lag)")
    p.add_argument("--drift", action="store_true", help="also fit a linear clock drift")
    p.add_argument("--gyro-bias-term", action="store_true",
                   help="fit a constant gyro bias with the sensor-to-cluster rotation")
    p.add_argument("--no-ribbon", action="store_true", help="skip the ribbon picture (faster)")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for metrics.json, plots, report")
    p.add_argument("--json", action="store_true", help="print the metrics JSON on stdout")
    p.set_defaults(run=run)


# --- inputs --------------------------------------------------------------------------------------------------

@dataclass
class Reference:
    """Reference orientation ``q_lab_body`` (N, 4) at ``t_s``; ``body`` is the marker cluster, the reference's
    own body, or (BROAD) the IMU itself. ``given_alignment``: synchronised and aligned by its authors."""

    kind: str
    path: Path
    t_s: np.ndarray
    q_lab_body: np.ndarray
    movement: np.ndarray | None = None
    given_alignment: bool = False
    marker_residual_m: np.ndarray | None = None


def load_imu(path: Path, protocol: str | None) -> SampleBlock:
    """IMU samples from a BROAD HDF5, a samples CSV, or a recording / raw capture (decoded with ``protocol``)."""
    from drivers.broad import is_broad, read_broad

    if not path.is_file():
        raise InputError(f"{path}: no such IMU file")
    suffix = path.suffix.lower()
    if suffix in (".hdf5", ".h5"):
        if not is_broad(path):
            raise InputError(f"{path}: HDF5 file is not a BROAD trial (needs imu_gyr, opt_quat, …)")
        return read_broad(path).block
    if suffix == ".csv":
        from drivers.samples_csv import read_samples_csv

        return read_samples_csv(path)
    from drivers.capture import decode_capture, open_capture
    from drivers.protocols import PROTOCOLS, make_decoder
    from drivers.recording import is_mcap
    from drivers.sample import samples_to_block

    if not is_mcap(path) and protocol is None:
        raise InputError(f"{path}: not an IMU file this command reads (recording .mcap, samples CSV, BROAD "
                         f"HDF5); for a raw byte capture give --protocol ({', '.join(sorted(PROTOCOLS))})")
    capture = open_capture(path)
    protocol = protocol or (capture.recording.metadata.get("protocol") if capture.recording else None)
    if protocol is None:
        raise InputError(f"{path}: the recording does not name its protocol; give --protocol "
                         f"({', '.join(sorted(PROTOCOLS))})")
    decoder = make_decoder(protocol, sensor_id=capture.port)
    block = samples_to_block(decode_capture(capture, decoder))
    if len(block) < 2:
        raise InputError(f"{path}: fewer than 2 gyro samples decoded as {protocol} ({decoder.stats.summary()})")
    return block


def load_reference(path: Path, marker_names: list[str] | None, marker_unit: str | None,
                   static_s: tuple[float, float] | None = None) -> Reference:
    """Read REF by kind: BROAD HDF5, orientation CSV, or markers (C3D/TRC/CSV) turned into technical frames
    (cluster geometry from the ``static_s`` window when given)."""
    from rig.markers import is_marker_csv, read_markers
    from rig.technical_frames import cluster_geometry, fit_cluster

    if not path.is_file():
        raise InputError(f"{path}: no such reference file")
    suffix = path.suffix.lower()
    if suffix in (".hdf5", ".h5"):
        from drivers.broad import is_broad, read_broad

        if not is_broad(path):
            raise InputError(f"{path}: HDF5 reference is not a BROAD trial (needs opt_quat, movement, …)")
        trial = read_broad(path)
        return Reference("broad", path, trial.t_s, trial.opt_quat, trial.movement, given_alignment=True)
    if suffix == ".csv" and not is_marker_csv(path):
        from rig.orientation_csv import read_orientation_csv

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
    data = read_markers(path, marker_unit).select(marker_names)
    if len(data.names) < 3:
        raise InputError(f"{path}: a technical frame needs at least 3 markers, got {len(data.names)} "
                         f"({', '.join(data.names)})")
    geometry = None
    if static_s is not None:
        window = (data.t_s >= static_s[0]) & (data.t_s <= static_s[1])
        if not window.any():
            raise InputError(f"{path}: --static {static_s[0]:g},{static_s[1]:g} holds no marker frame; the "
                             f"capture spans {data.t_s[0]:.6g}–{data.t_s[-1]:.6g} s")
        geometry = cluster_geometry(data.positions_m, window)
    fit = fit_cluster(data.positions_m, geometry)
    valid = fit.valid
    if valid.mean() < 0.5:
        raise InputError(f"{path}: too few visible markers: only {valid.sum()} of {len(valid)} frames have at "
                         f"least 3 of {', '.join(data.names)} visible (need half); check --markers")
    return Reference("markers", path, data.t_s, fit.q_lab_cluster, marker_residual_m=fit.residual_rms_m)


def read_estimate(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from rig.orientation_csv import read_orientation_csv

    t, q = read_orientation_csv(path)
    return t, quat.normalize(q)


# --- the check -----------------------------------------------------------------------------------------------

class Progress:
    """A one-line progress bar on stderr (redrawn in place on a terminal, one line per step otherwise)."""

    def __init__(self, total: int, label: str, enabled: bool = True):
        self.total, self.label, self.done, self.enabled = total, label, 0, enabled
        self.tty = sys.stderr.isatty()

    def step(self, what: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        filled = int(20 * self.done / self.total)
        line = f"{self.label} [{'#' * filled}{'.' * (20 - filled)}] {self.done}/{self.total} {what}"
        if self.tty:
            print(f"\r{line:<100}", end="" if self.done < self.total else "\n", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)


def _sub_block(block: SampleBlock, start: int) -> SampleBlock:
    def cut(a):
        return None if a is None else a[start:]

    return SampleBlock(t_s=block.t_s[start:], gyro_rad_s=block.gyro_rad_s[start:], accel_m_s2=cut(block.accel_m_s2),
                       mag=cut(block.mag), mag_unit=block.mag_unit, delta_q_wxyz=cut(block.delta_q_wxyz),
                       flags=block.flags[start:], sensor_id=block.sensor_id)


def _interp_vectors(t_src: np.ndarray, v: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    out = np.full((len(t_dst), v.shape[1]), np.nan)
    inside = (t_dst >= t_src[0]) & (t_dst <= t_src[-1])
    for c in range(v.shape[1]):
        out[inside, c] = np.interp(t_dst[inside], t_src, v[:, c])
    return out


def _resolve_bias(spec: str, block: SampleBlock, warnings: list[str]):
    from rig.bias import BiasEstimate, resolve_bias

    try:
        return resolve_bias(spec, block.t_s, block.gyro_rad_s)
    except InputError as exc:
        if spec != "auto":
            raise
        warnings.append(f"gyro bias not removed: {exc}")
        return BiasEstimate(np.zeros(3), "none")


def check_one(imu_path: Path, ref_path: Path, opts: dict, progress: Progress | None = None) -> tuple[dict, dict]:
    """Run the whole check of one IMU file; returns ``(metrics, arrays for the report)``."""
    from rig import align, metrics
    from rig.estimators import ESTIMATORS, estimate

    def step(what):
        if progress:
            progress.step(what)

    block = load_imu(imu_path, opts.get("protocol"))
    ref = load_reference(ref_path, opts.get("markers"), opts.get("marker_unit"), opts.get("static"))
    step("inputs read")
    warnings: list[str] = []
    rate_imu = align.nominal_rate_hz(block.t_s)
    rate_ref = align.nominal_rate_hz(ref.t_s)
    gyro_lp = align.lowpass(block.gyro_rad_s, rate_imu)
    omega_ref = align.body_rate_from_orientation(ref.t_s, ref.q_lab_body)
    omega_ref_lp = align.lowpass(omega_ref, rate_ref)
    speed_imu = np.linalg.norm(gyro_lp, axis=1)
    speed_ref = np.linalg.norm(omega_ref_lp, axis=1)
    same_file = ref.given_alignment and imu_path.resolve() == ref.path.resolve()
    find = align.estimate_time_offset_with_drift if opts.get("drift") else align.estimate_time_offset
    if not same_file:
        for what, speed in (("IMU", speed_imu), ("reference", speed_ref)):
            with np.errstate(invalid="ignore"):
                n_moving = int((speed > align.MOVING_RATE_RAD_S).sum())
            if n_moving < align.MIN_MOVING_SAMPLES:
                raise InputError(f"no motion to align on: the {what} turns faster than {align.MOVING_RATE_RAD_S:g} "
                                 f"rad/s in only {n_moving} samples; record the sensor turning about several axes")
    hint_s = opts.get("time_offset", 0.0)
    try:
        sync = find(block.t_s + hint_s, speed_imu, ref.t_s, speed_ref, max_lag_s=opts.get("max_lag", 2.0))
    except InputError:
        if not same_file:
            raise
        sync = None      # BROAD's own time base is used anyway; nothing to measure against
    if sync is not None:
        sync.offset_s += hint_s
        sync.t0_imu_s -= hint_s
    out: dict = {"imu": str(imu_path), "reference": str(ref_path), "reference_kind": ref.kind}
    if same_file:
        # BROAD's authors synchronised the trial: keep their time base, report what the method finds.
        out["time_offset_s"] = 0.0
        out["clock_drift_ppm"] = 0.0
        t_imu_ref = block.t_s.copy()
    else:
        warnings += sync.warnings
        out["time_offset_s"] = sync.offset_s
        out["clock_drift_ppm"] = sync.drift_ppm
        t_imu_ref = sync.to_reference_clock(block.t_s)
    out["time_offset_measured_s"] = sync.offset_s if sync else None
    out["time_sync_correlation"] = sync.peak_correlation if sync else None
    step("time offset")

    if ref.given_alignment:
        q_cs = quat.IDENTITY.copy()
        out["mount_given"] = True
    else:
        omega_s = _interp_vectors(t_imu_ref, gyro_lp, ref.t_s)
        mount = align.sensor_to_cluster(omega_s, omega_ref_lp, with_bias=opts.get("gyro_bias_term", False))
        warnings += mount.warnings
        q_cs = mount.q_cluster_sensor
        out["mount_given"] = False
        out["mount_singular_values"] = mount.singular_values
        out["mount_residual_deg_s"] = float(np.degrees(mount.residual_rms_rad_s))
        out["mount_samples"] = mount.n_samples
        if mount.bias_rad_s is not None:
            out["mount_gyro_bias_rad_s"] = mount.bias_rad_s
    out["q_cluster_sensor"] = q_cs
    out["misalignment_deg"] = float(np.degrees(quat.angle_between_rad(quat.IDENTITY, q_cs)))
    step("sensor-to-cluster rotation")

    q_ref = quat.multiply(ref.q_lab_body, q_cs)              # q_lab_sensor at the reference times
    valid_ref = np.isfinite(q_ref).all(axis=1)
    movement = ref.movement if ref.movement is not None else metrics.movement_mask(ref.t_s, omega_ref_lp)
    out["movement_mask"] = "reference file" if ref.movement is not None else \
        f"|ω| > {metrics.MOVING_RATE_RAD_S} rad/s dilated {metrics.MOVEMENT_DILATE_S} s"
    out["reference_gap_fraction"] = float(1.0 - valid_ref.mean())
    if ref.marker_residual_m is not None:
        res = ref.marker_residual_m[np.isfinite(ref.marker_residual_m)]
        out["marker_residual_rms_mm"] = {"median": float(np.median(res) * 1e3), "max": float(res.max() * 1e3)}

    series: dict[str, np.ndarray] = {}
    alignments: dict[str, dict] = {}
    names = opts.get("estimators")
    if not names:
        names = [n for n in ESTIMATORS if n.startswith(GYRO_ONLY_PREFIX) or block.accel_m_s2 is not None]
        if len(names) < len(ESTIMATORS):
            warnings.append(f"{imu_path}: no accelerometer columns, so only {', '.join(names)} ran")
    bias = _resolve_bias(opts.get("bias", "auto"), block, warnings)
    out["gyro_bias_rad_s"] = bias.bias_rad_s
    out["gyro_bias_source"] = bias.summary()
    # With a BROAD reference (ENU, heading from magnetic north) an estimator that reads the magnetometer is
    # scored as it is; one without has an arbitrary heading, fitted. A lab frame is unknown: fit the rotation.
    has_mag = block.mag is not None and np.isfinite(block.mag).all()
    fit_mode = ("given" if has_mag else "heading") if ref.kind == "broad" else "full"
    if opts.get("estimate"):
        est_path = Path(opts["estimate"])
        t_e, q_e = read_estimate(est_path)
        t_e_ref = sync.to_reference_clock(t_e) if not same_file else t_e
        fit = align.fit_reference_alignment(align.interpolate_quat(t_e_ref, q_e, ref.t_s), q_ref, movement & valid_ref,
                                            heading_only=ref.kind == "broad")
        warnings += fit.warnings
        series[est_path.stem] = align.interpolate_quat(t_e_ref, quat.multiply(fit.q_refomc_refimu, q_e), ref.t_s)
        alignments[est_path.stem] = {"mode": fit.mode, "q_refomc_refimu": fit.q_refomc_refimu,
                                     "angle_deg": fit.angle_deg, "spread_deg": fit.spread_deg}
        names = []
    q_ref_at_imu = align.interpolate_quat(ref.t_s, q_ref, t_imu_ref)
    for name in names:
        if name.startswith(GYRO_ONLY_PREFIX):
            first = np.flatnonzero(np.isfinite(q_ref_at_imu).all(axis=1))
            if len(first) == 0:
                raise InputError(f"{ref_path}: no reference orientation during the IMU recording to start from")
            k0 = int(first[0])
            q_sub = estimate(name, _sub_block(block, k0), q0=q_ref_at_imu[k0], bias_rad_s=bias.bias_rad_s)
            q_est = np.full((len(block), 4), np.nan)
            q_est[k0:] = q_sub
            alignments[name] = {"mode": "start", "q_refomc_refimu": quat.IDENTITY, "angle_deg": 0.0,
                                "start_time_s": float(t_imu_ref[k0])}
        else:
            q_raw = estimate(name, block, bias_rad_s=bias.bias_rad_s)
            if fit_mode == "given":
                q_est = q_raw
                alignments[name] = {"mode": "given", "q_refomc_refimu": quat.IDENTITY, "angle_deg": 0.0}
            else:
                fit = align.fit_reference_alignment(align.interpolate_quat(t_imu_ref, q_raw, ref.t_s), q_ref,
                                                    movement & valid_ref, heading_only=fit_mode == "heading")
                warnings += [f"{name}: {w}" for w in fit.warnings]
                q_est = quat.multiply(fit.q_refomc_refimu, q_raw)
                alignments[name] = {"mode": fit.mode, "q_refomc_refimu": fit.q_refomc_refimu,
                                    "angle_deg": fit.angle_deg, "spread_deg": fit.spread_deg}
        series[name] = align.interpolate_quat(t_imu_ref, q_est, ref.t_s)
    step("estimators")

    per: dict[str, dict] = {}
    errors_deg: dict[str, dict[str, np.ndarray]] = {}
    scored = None
    up = "z" if ref.kind == "broad" else opts.get("lab_up", "z")
    q_ref_up = metrics.to_z_up(q_ref, up)
    out["lab_up"] = up
    for name, q_est in series.items():
        e = metrics.error_angles(metrics.to_z_up(q_est, up), q_ref_up)
        s = metrics.summarise(ref.t_s, e, movement)
        per[name] = {**s.as_dict(), "alignment": alignments[name]}
        errors_deg[name] = {"total": np.degrees(e.total_rad), "heading": np.degrees(e.heading_rad),
                            "inclination": np.degrees(e.inclination_rad)}
        scored = movement & np.isfinite(e.total_rad) if scored is None else scored
    primary = next(iter(per))
    out["estimator"] = primary
    for k in ("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg", "drift_deg_per_min",
              "samples_scored"):
        out[k] = per[primary][k]
    out["max_error_deg"] = per[primary]["max_total_deg"]
    out["q_refomc_refimu"] = per[primary]["alignment"]["q_refomc_refimu"]
    out["estimators"] = per
    out["warnings"] = warnings
    if out["samples_scored"] == 0:
        raise InputError(f"{imu_path} against {ref_path}: no sample to score (the IMU and the reference do not "
                         f"overlap in movement)")
    step("metrics")
    arrays = {"t_ref": ref.t_s, "errors_deg": errors_deg, "scored": scored, "series": series,
              "sync": sync, "speed_ref": speed_ref, "speed_imu": speed_imu, "t_imu_ref": t_imu_ref}
    return out, arrays


def write_report(outdir: Path, m: dict, arrays: dict, ribbon: bool) -> None:
    from imurig import report

    outdir.mkdir(parents=True, exist_ok=True)
    report.write_metrics_json(outdir / "metrics.json", m)
    images = [outdir / "errors.png"]
    report.plot_errors(images[0], arrays["t_ref"], arrays["errors_deg"], arrays["scored"],
                       title=f"{Path(m['imu']).name}: error against {Path(m['reference']).name}")
    s = arrays["sync"]
    if s is not None:
        images.append(outdir / "sync.png")
        report.plot_sync(images[-1], s.lags_s, s.correlation, m["time_offset_measured_s"], arrays["t_ref"],
                         arrays["speed_ref"], arrays["t_imu_ref"], arrays["speed_imu"])
    if ribbon:
        name = m["estimator"]
        images.append(outdir / "ribbon_error.png")
        report.render_error_ribbon(images[-1], arrays["series"][name], arrays["errors_deg"][name]["total"])
    report.write_html(outdir / "report.html", m, images, title=f"imurig check: {Path(m['imu']).name}")


def _check_and_report(imu_path: str, ref_path: str, opts: dict, outdir: str, show_progress: bool) -> dict:
    progress = Progress(6, Path(imu_path).name, enabled=show_progress)
    m, arrays = check_one(Path(imu_path), Path(ref_path), opts, progress)
    write_report(Path(outdir), m, arrays, ribbon=not opts.get("no_ribbon"))
    progress.step("report written")
    return m


def _worker(job: tuple) -> tuple[str, dict | None, str | None]:
    imu_path, ref_path, opts, outdir = job
    try:
        return imu_path, _check_and_report(imu_path, ref_path, opts, outdir, False), None
    except InputError as exc:
        return imu_path, None, str(exc)


def _expand(inputs: list[str]) -> list[Path]:
    paths: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix.lower() in IMU_SUFFIXES)
            if not found:
                raise InputError(f"{p}: folder holds no IMU file ({', '.join(IMU_SUFFIXES)})")
            paths += found
        else:
            paths.append(p)
    return paths


def _reference_for(imu: Path, reference: str | None) -> Path:
    if reference:
        return Path(reference)
    if imu.suffix.lower() in (".hdf5", ".h5"):
        return imu
    raise InputError(f"{imu}: give --reference REF (markers, orientation CSV or BROAD HDF5)")


def run(args) -> int:
    static = None
    if args.static:
        from imurig.commands._common import parse_floats

        static = tuple(parse_floats(args.static, 2, "--static"))
    opts = {"protocol": args.protocol, "markers": args.markers.split(",") if args.markers else None,
            "marker_unit": args.marker_unit, "estimators": args.estimator, "estimate": args.estimate,
            "max_lag": args.max_lag, "drift": args.drift, "gyro_bias_term": args.gyro_bias_term,
            "no_ribbon": args.no_ribbon, "bias": args.bias, "time_offset": args.time_offset,
            "lab_up": args.lab_up, "static": static}
    if args.estimator:
        from rig.estimators import ESTIMATORS

        unknown = [n for n in args.estimator if n not in ESTIMATORS]
        if unknown:
            raise InputError(f"--estimator: {', '.join(unknown)} not available; choose from {', '.join(ESTIMATORS)}")
    if args.max_lag <= 0:
        raise InputError(f"--max-lag must be > 0 s, got {args.max_lag}")
    imus = _expand(args.imu)
    outdir = Path(args.output)
    if len(imus) == 1:
        m = _check_and_report(str(imus[0]), str(_reference_for(imus[0], args.reference)), opts, str(outdir), True)
        for w in m["warnings"]:
            print(f"imurig check: warning: {w}", file=sys.stderr)
        print(f"imurig check: {imus[0]}: offset {m['time_offset_s'] * 1e3:.2f} ms, mount {m['misalignment_deg']:.2f}°, "
              f"{m['estimator']} RMSE {m['rmse_total_deg']:.3f}° over {m['samples_scored']} samples; "
              f"wrote {outdir / 'report.html'}", file=sys.stderr)
        if args.json:
            from imurig.report import jsonable

            print(json.dumps(jsonable(m), indent=2))
        return 0
    jobs = [(str(p), str(_reference_for(p, args.reference)), opts, str(outdir / p.stem)) for p in imus]
    results = []
    progress = Progress(len(jobs), "imurig check")
    with ProcessPoolExecutor(max_workers=2) as pool:
        for imu_path, m, err in pool.map(_worker, jobs):
            results.append((imu_path, m, err))
            progress.step(Path(imu_path).name)
    return _write_summary(outdir, results, args.json)


def _write_summary(outdir: Path, results: list, as_json: bool) -> int:
    from imurig.report import jsonable

    outdir.mkdir(parents=True, exist_ok=True)
    header = ["imu", "estimator", *SUMMARY_KEYS, "time_offset_s", "misalignment_deg", "error"]
    rows = []
    for imu_path, m, err in results:
        if m is None:
            rows.append([imu_path, "", *[""] * len(SUMMARY_KEYS), "", "", err])
            continue
        for name, e in m["estimators"].items():
            rows.append([imu_path, name, *[e[k] for k in SUMMARY_KEYS], m["time_offset_s"], m["misalignment_deg"], ""])
    with open(outdir / "summary.csv", "w", newline="") as f:
        csv.writer(f).writerows([header, *rows])
    widths = [max(len(Path(r[0]).name) for r in rows), 10]
    print(f"{'imu':<{widths[0]}} {'estimator':<10} {'total°':>8} {'heading°':>9} {'incl°':>7} {'drift°/min':>10} "
          f"{'samples':>8}", file=sys.stderr)
    for r in rows:
        if r[-1]:
            print(f"{Path(r[0]).name:<{widths[0]}} error: {r[-1]}", file=sys.stderr)
            continue
        print(f"{Path(r[0]).name:<{widths[0]}} {r[1]:<10} {r[2]:8.3f} {r[3]:9.3f} {r[4]:7.3f} {r[6]:10.3f} "
              f"{r[7]:8d}", file=sys.stderr)
    print(f"imurig check: wrote {outdir / 'summary.csv'}", file=sys.stderr)
    if as_json:
        print(json.dumps(jsonable({Path(p).stem: m for p, m, _ in results if m is not None}), indent=2))
    failed = [r for r in results if r[2]]
    return 1 if failed else 0
