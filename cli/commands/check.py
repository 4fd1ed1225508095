"""``imurig check IMU... [--reference REF] [--rig RIG.toml] -o OUTDIR``: score orientation against optical markers or
a reference, one sensor or a whole rig.

The check itself is the library's (``rig.check.sensor_check`` for one sensor: time offset, sensor-to-cluster rotation,
estimators, BROAD error metrics; ``rig.check.rig_check`` for a rig: the same per sensor and body, one clock, and the
joints); this command turns its arguments into a ``CheckParams``, shows progress, runs a folder of logs (each
paired with its own reference) as a batch, in a process pool (``--jobs``) or on a Dask cluster (``--scheduler``),
resumable (``cli.sessions.check_batch``), and writes ``metrics.json``, plots, a ribbon coloured
by error and ``report.html`` (``cli.report``), and for several logs ``summary.csv`` and ``summary.html``.
A sensor calibration (``--calibration`` for one sensor, the ``--rig`` file's ``[sensor.ID]`` tables) corrects the
samples first, and the same trial is scored uncalibrated too, side by side (``rig.check.calibration_effect``).
"""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from imurig.drivers.inputs import AUTO, FILE_SUFFIXES
from imurig.drivers.protocols import PROTOCOLS
from imurig.errors import InputError

# rig.check.sensor_check pulls in scipy (a second at start-up), and every command's parser is built at start
if TYPE_CHECKING:
    from imurig.rig.check.sensor_check import CheckParams, CheckResult

SUMMARY_KEYS = ("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg", "max_total_deg",
                "drift_deg_per_min", "samples_scored")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "check", help="score orientation against optical markers or a reference (metrics.json, plots, report)",
        description="Score IMU orientation against a reference: optical markers (C3D, TRC, CSV), a reference "
                    "orientation CSV (t,qw,qx,qy,qz) or a BROAD trial. Finds the time offset, the "
                    "sensor-to-cluster rotation and the reference alignment, then the BROAD error metrics.")
    p.add_argument("imu", nargs="+", metavar="IMU",
                   help="recording (.mcap), samples CSV, BROAD HDF5, or a folder of them (several: summary.csv); "
                        "with --rig: one recording with a port per sensor, SENSOR=PATH for each sensor, or a "
                        "folder of recordings")
    p.add_argument("--reference", "-r", metavar="REF",
                   help="C3D/TRC/CSV markers, orientation CSV or BROAD HDF5 (default: the IMU file itself if BROAD); "
                        "for a folder of logs, a folder whose files share the logs' names (same stem)")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="check a whole rig: each body's reference named in the rig file (markers = [...] or "
                        "reference = \"NAME\"), one clock offset, each mount, body and joint")
    p.add_argument("--pairs", metavar="PAIRS.csv",
                   help="for a folder of logs: a CSV 'log,reference' pairing each log (file name or stem) with its "
                        "reference file (relative to the CSV)")
    p.add_argument("--jobs", "-j", type=int, default=None, metavar="N",
                   help="logs checked at once (default: every core)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="for a folder of logs: check them on the Dask cluster of this scheduler instead of the local "
                        "process pool (extra 'cluster'; the files must be at the same paths on every worker)")
    p.add_argument("--force", action="store_true",
                   help="for a folder of logs: check every log again (default: a log whose outputs are newer than "
                        "its inputs, checked with the same parameters, is skipped and its stored metrics summarised)")
    p.add_argument("--markers", metavar="A,B,C[,...]", type=lambda text: tuple(text.split(",")),
                   help="cluster markers in order; the first three define the cluster frame (default: all)")
    p.add_argument("--static", dest="static_s", metavar="T0,T1",
                   help="reference-clock window (s) to take the cluster geometry from (default: every frame "
                        "where all the markers are visible)")
    p.add_argument("--marker-unit", choices=("m", "mm"), default=None,
                   help="unit of a marker CSV (and of a TRC without one); default m")
    p.add_argument("--lab-up", choices=("x", "y", "z"), default="z",
                   help="up axis of the marker lab frame, for heading and inclination (default z; BROAD is ENU)")
    p.add_argument("--estimator", dest="estimators", nargs="+", default=None, metavar="NAME",
                   help="estimators to score side by side: gyro, vqf, fusion (those installed; default: every "
                        "one the input can feed)")
    p.add_argument("--estimate", dest="estimate_path", nargs="+", metavar="ORIENT.csv",
                   help="score this orientation series (t,qw,qx,qy,qz on the IMU clock) instead of estimating; "
                        "with --rig, SENSOR=ORIENT.csv for every sensor")
    p.add_argument("--bias", default="auto", metavar="SPEC",
                   help="gyro bias subtracted before estimating: auto (first rest phase; none if there is no "
                        "rest), none, X,Y,Z in rad/s, or rest:T0,T1 in s (default auto)")
    p.add_argument("--protocol", choices=[*sorted(PROTOCOLS), AUTO],
                   help="wire protocol of a raw capture or a recording that does not name one; auto: guess it")
    p.add_argument("--port", action="append", metavar="[SENSOR=]PORT",
                   help="raw channel of a recording with several ports; with --rig, SENSOR=PORT for a sensor whose "
                        "port is not named like it (repeat)")
    p.add_argument("--max-lag", dest="max_lag_s", type=float, default=2.0, metavar="S",
                   help="the fine clock search looks within ±S seconds of the best match that a coarse search over "
                        "the whole overlap of the recordings finds (default 2)")
    p.add_argument("--time-offset", dest="time_offset_s", type=float, default=0.0, metavar="S",
                   help="seconds added to the IMU times before the search: only a hint (the coarse search finds "
                        "offsets of any size); the offset reported includes it")
    p.add_argument("--drift", action="store_true", help="also fit a linear clock drift")
    p.add_argument("--gyro-bias-term", action="store_true",
                   help="fit a constant gyro bias with the sensor-to-cluster rotation")
    p.add_argument("--no-ribbon", action="store_true", help="skip the ribbon picture (faster)")
    p.add_argument("--calibration", metavar="[SENSOR=]RIG.toml",
                   help="one sensor: apply the sensor calibration of this rig file's [sensor.ID] table (SENSOR= "
                        "picks one of several); with --rig, the rig file's own tables apply. A calibrated check "
                        "also scores the raw samples: the report shows both side by side")
    p.add_argument("--no-calibration", action="store_true",
                   help="apply no sensor calibration (not even the --rig file's tables), and score only the raw "
                        "samples")
    p.add_argument("--no-joint-heading", action="store_true",
                   help="with --rig: score each sensor's own heading (default: a body whose joint the rig file "
                        "describes well enough, a hinge with its hinge_axis, angles = 'zx' or a ball joint with "
                        "sensor_position_m, has its heading held to its parent's for vqf and fusion, smoothed over "
                        "the recording)")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for metrics.json, plots, report")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the files of an earlier check in OUTDIR (default: refuse; other files are kept)")
    p.add_argument("--json", action="store_true", help="print the metrics JSON on stdout")
    p.set_defaults(run=run)


# --- the command ---------------------------------------------------------------------------------------------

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


def params_from(args) -> CheckParams:
    """The library's parameters from the parsed arguments (argparse dests are the field names)."""
    from imurig.rig.check.sensor_check import CheckParams

    static = None
    if args.static_s:
        from imurig.cli.commands._common import parse_floats

        static = tuple(parse_floats(args.static_s, 2, "--static"))
    rig = getattr(args, "rig", None)
    port = args.port[-1] if args.port and not rig else None
    estimate = args.estimate_path[0] if args.estimate_path and not rig else None
    if args.estimate_path and len(args.estimate_path) > 1 and not rig:
        raise InputError("--estimate takes one orientation file (several, SENSOR=PATH, with --rig)")
    calibration, source = None, ""
    if rig and getattr(args, "calibration", None):
        raise InputError("--calibration is for one sensor; with --rig, the rig file's own [sensor.ID] tables apply "
                         "(--no-calibration: none)")
    if not rig:
        from imurig.cli.commands._common import chosen_calibration

        calibration, source = chosen_calibration(args, None, "check")
    return CheckParams(protocol=args.protocol, port=port, markers=args.markers, marker_unit=args.marker_unit,
                       static_s=static, lab_up=args.lab_up, estimators=args.estimators,
                       estimate_path=estimate, bias=args.bias, max_lag_s=args.max_lag_s,
                       time_offset_s=args.time_offset_s, drift=args.drift, gyro_bias_term=args.gyro_bias_term,
                       calibration=calibration, calibration_source=source,
                       rig_calibration=not getattr(args, "no_calibration", False),
                       joint_heading=not getattr(args, "no_joint_heading", False))


def write_report(outdir: Path, result: CheckResult, ribbon: bool) -> None:
    from imurig.cli import report

    m = result.metrics
    outdir.mkdir(parents=True, exist_ok=True)
    report.write_metrics_json(outdir / "metrics.json", m)
    images = [outdir / "errors.png"]
    report.plot_errors(images[0], result.t_ref_s, result.errors_deg, result.scored,
                       title=f"{Path(m['imu']).name}: error against {Path(m['reference']).name}")
    s = result.sync
    if s is not None:
        images.append(outdir / "sync.png")
        report.plot_sync(images[-1], s.lags_s, s.correlation, m["time_offset_measured_s"], result.t_ref_s,
                         result.speed_ref_rad_s, result.t_imu_on_ref_s, result.speed_imu_rad_s)
    if ribbon:
        name = m["estimator"]
        images.append(outdir / "ribbon_error.png")
        report.render_error_ribbon(images[-1], result.t_ref_s, result.series[name],
                                   result.errors_deg[name]["total"])
    report.write_html(outdir / "report.html", m, images, title=f"imurig check: {Path(m['imu']).name}")


def _check_and_report(imu_path: str, ref_path: str, params: CheckParams, outdir: str, ribbon: bool,
                      show_progress: bool) -> CheckResult:
    from imurig.rig.check.sensor_check import CHECK_STEPS, check_one

    progress = Progress(len(CHECK_STEPS) + 1, Path(imu_path).name, enabled=show_progress)
    result = check_one(imu_path, ref_path, params, progress.step)
    write_report(Path(outdir), result, ribbon)
    progress.step("report written")
    return result


def _worker(job: tuple) -> tuple[str, dict | None, str | None, tuple[str, ...]]:
    imu_path, ref_path, params, outdir, ribbon, rig = job
    try:
        if rig is not None:
            result = _check_rig_and_report([imu_path], ref_path, params, outdir, rig, False)
        else:
            result = _check_and_report(imu_path, ref_path, params, outdir, ribbon, False)
        return imu_path, result.metrics, None, result.notes
    except InputError as exc:
        return imu_path, None, str(exc), ()


def _expand(inputs: list[str], suffixes=FILE_SUFFIXES) -> list[Path]:
    paths: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix.lower() in suffixes)
            if not found:
                raise InputError(f"{p}: folder holds no IMU file ({', '.join(suffixes)})")
            paths += found
        else:
            paths.append(p)
    return paths


def _say(text: str) -> None:
    print(f"imurig check: {text}", file=sys.stderr)


REFERENCE_SUFFIXES = (".c3d", ".trc", ".csv", ".hdf5", ".h5")


def read_pairs(path: str) -> dict[str, Path]:
    """``--pairs``: a CSV ``log,reference`` (a header line is optional) -> {log name and stem: reference path}."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"--pairs {p}: no such file")
    out: dict[str, Path] = {}
    with open(p, newline="") as f:
        for line_no, row in enumerate(csv.reader(f), start=1):
            row = [c.strip() for c in row]
            if not row or not row[0] or row[0].startswith("#") or (line_no == 1 and row[0].lower() == "log"):
                continue
            if len(row) < 2 or not row[1]:
                raise InputError(f"--pairs {p}:{line_no}: write log,reference")
            ref = Path(row[1]) if Path(row[1]).is_absolute() else p.parent / row[1]
            out[row[0]] = ref
            out[Path(row[0]).stem] = ref
    return out


def reference_of(log: Path, reference: str | None, pairs: dict[str, Path] | None) -> Path:
    """A log's reference in a batch: its ``--pairs`` entry, else the file of the same stem in a ``--reference``
    folder, else ``--reference`` itself (one reference for all), else the log itself when it is a BROAD trial."""
    from imurig.rig.check.reference import reference_for

    if pairs is not None:
        for key in (log.name, log.stem, str(log)):
            if key in pairs:
                return pairs[key]
        raise InputError(f"--pairs: no reference for {log.name}")
    if reference and Path(reference).is_dir():
        found = [f for f in sorted(Path(reference).iterdir()) if f.stem == log.stem
                 and f.suffix.lower() in REFERENCE_SUFFIXES and f.resolve() != log.resolve()]
        if not found:
            raise InputError(f"--reference {reference}: no file named {log.stem}.* "
                             f"({', '.join(REFERENCE_SUFFIXES)}) for {log.name}; or pair them with --pairs")
        return found[0]
    return reference_for(log, reference)


def run(args) -> int:
    from imurig.cli.commands._common import check_output

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs takes a positive number of processes, got {args.jobs}")
    if args.scheduler and args.jobs is not None:
        raise InputError("give --jobs (the local process pool) or --scheduler (a Dask cluster), not both")
    if args.scheduler:
        from imurig.cli.sessions.check_batch import check_address

        check_address(args.scheduler)
    params = params_from(args)
    outdir = check_output(args.output, "-o", folder=True, overwrite=args.overwrite,
                          inputs=[*args.imu, args.reference, args.rig, args.pairs, *(args.estimate_path or ()),
                                  (args.calibration or "").rpartition("=")[2] or None],
                          writes=_writes(args, params))
    from imurig.errors import require_module

    require_module("matplotlib", "report", "the check's report (its plots)")
    pairs = read_pairs(args.pairs) if args.pairs else None
    if args.rig:
        return _run_rig(args, params, outdir, pairs)
    imus = _expand(args.imu)
    ribbon = not args.no_ribbon
    if len(imus) == 1 and pairs is None and not (args.reference and Path(args.reference).is_dir()):
        from imurig.rig.check.reference import reference_for

        if args.scheduler:
            raise InputError(f"--scheduler {args.scheduler}: is for a folder of logs; one log is checked here "
                             f"(leave out --scheduler)")
        result = _check_and_report(str(imus[0]), str(reference_for(imus[0], args.reference)), params, str(outdir),
                                   ribbon, True)
        m = result.metrics
        return _finish(result, f"{imus[0]}: offset {m['time_offset_s'] * 1e3:.2f} ms, mount "
                               f"{m['misalignment_deg']:.2f}°, {m['estimator']} RMSE {m['rmse_total_deg']:.3f}° over "
                               f"{m['samples_scored']} samples; wrote {outdir / 'report.html'}", args.json)
    return _run_batch(_batch_jobs(args, params, outdir, pairs), outdir, args)


def _batch_jobs(args, params, outdir: Path, pairs) -> list[tuple]:
    """A batch's jobs, one per log: ``(imu_path, ref_path, params, outdir/stem, ribbon, rig_path)``."""
    if args.rig:
        logs, ribbon, rig = _expand(list(args.imu), (".mcap",)), False, args.rig
    else:
        logs, ribbon, rig = _expand(args.imu), not args.no_ribbon, None
    return [(str(p), str(reference_of(p, args.reference, pairs)), params, str(outdir / p.stem), ribbon, rig)
            for p in logs]


#: the files one check writes in its folder (a single check's and a rig check's)
REPORT_FILES = ("metrics.json", "report.html", "errors.png", "sync.png", "ribbon_error.png", "bodies.png",
                "joints.png")
SUMMARY_FILES = ("summary.csv", "summary.html")


def _writes(args, params=None) -> tuple[str, ...]:
    """The files (relative to -o) this check would write: one report, or a summary and a report per log. In a
    batch, a log's folder that holds this same job's outputs (``cli.sessions.check_batch``: resumed, skipped or
    redone) is not counted, nor the summary when some log's is (it is that batch's own)."""
    items = list(args.imu)
    if args.rig:
        folders = [i for i in items if "=" not in i and Path(i).is_dir()]
        logs = _expand(folders, (".mcap",)) if folders and len(folders) == len(items) else []
    else:
        logs = _expand(items)
        if len(logs) == 1 and args.pairs is None and not (args.reference and Path(args.reference).is_dir()):
            logs = []
    if not logs:
        return REPORT_FILES
    own = _own_logs(args, params)
    summary = () if own else SUMMARY_FILES
    return summary + tuple(f"{p.stem}/{name}" for p in logs if p.stem not in own for name in REPORT_FILES)


def _own_logs(args, params) -> set[str]:
    """The stems of a batch's logs whose folders hold this same job's outputs, finished or begun."""
    from imurig.cli.sessions.check_batch import owned

    if params is None or not Path(args.output).is_dir():
        return set()
    try:
        pairs = read_pairs(args.pairs) if args.pairs else None
        jobs = _batch_jobs(args, params, Path(args.output), pairs)
    except InputError:           # said again, in its place, when the batch is made
        return set()
    return {Path(job[0]).stem for job in jobs if owned(job)}


def _calibration_said(m: dict) -> str:
    """What corrected the samples, for the summary line: ``calibrated mag, gyro (imu of cal.toml)``, per sensor
    for a rig, ``uncalibrated``."""
    cal = m.get("calibration", {})
    applied = cal.get("applied", {})
    said = {v for v in applied.values()}
    if said <= {"uncalibrated"}:
        return "uncalibrated"
    text = next(iter(said)) if len(applied) == 1 else "; ".join(f"{s} {v}" for s, v in applied.items())
    return f"{text} ({cal['source']})" if cal.get("source") else text


def _finish(result, summary: str, as_json: bool) -> int:
    """One check's notes, warnings and summary line on stderr (with the calibration's before/after table when
    there is one), its metrics on stdout with ``--json``."""
    from imurig.rig.check.calibration_effect import before_after_text

    for note in result.notes:
        _say(note)
    for w in result.metrics["warnings"]:
        print(f"imurig check: warning: {w}", file=sys.stderr)
    rows = result.metrics.get("calibration", {}).get("before_after")
    if rows:
        _say("RMSE uncalibrated (raw) vs calibrated (cal), degrees:")
        print(before_after_text(rows), file=sys.stderr)
    _say(f"sensor calibration: {_calibration_said(result.metrics)}")
    _say(summary)
    if as_json:
        from imurig.cli.report import jsonable

        print(json.dumps(jsonable(result.metrics), indent=2))
    return 0


def _run_batch(jobs: list[tuple], outdir: Path, args) -> int:
    from imurig.cli.sessions.check_batch import run_batch

    progress = Progress(len(jobs), "imurig check")
    results = run_batch(jobs, _worker, processes=args.jobs, scheduler=args.scheduler, force=args.force,
                        step=progress.step, say=_say)
    refs = {job[0]: job[1] for job in jobs}
    return _write_summary(outdir, results, args.json, refs)


# --- a rig ---------------------------------------------------------------------------------------------------

def _rig_inputs(args) -> tuple[dict[str, str] | None, dict[str, str] | None]:
    """``--port SENSOR=PORT`` and ``--estimate SENSOR=PATH`` of a rig check."""
    ports = None
    if args.port:
        from imurig.drivers.ports import sensor_ports

        ports = {s: p for s, p in sensor_ports(args.port).items()}
        bare = [p for p in args.port if "=" not in p]
        if bare:
            raise InputError(f"--port with --rig takes SENSOR=PORT, got {', '.join(bare)}")
    estimates = None
    if args.estimate_path:
        estimates = {}
        for item in args.estimate_path:
            sensor, sep, path = item.partition("=")
            if not sep or not sensor or not path:
                raise InputError(f"--estimate with --rig takes SENSOR=ORIENT.csv for each sensor, got {item!r}")
            estimates[sensor] = path
    return ports, estimates


def _check_rig_and_report(imu_items: list[str], ref_path: str, params, outdir: str, rig_path: str,
                          show_progress: bool, ports=None, estimates=None):
    from imurig.cli import report
    from imurig.rig.check.rig_check import RIG_STEPS, check_rig
    from imurig.rig.model import load_rig

    rig = load_rig(rig_path)
    label = Path(imu_items[0]).name if len(imu_items) == 1 else Path(rig_path).stem
    progress = Progress(len(RIG_STEPS) + len(rig.sensors) - 1 + 1, label, enabled=show_progress)
    result = check_rig(rig, imu_items, ref_path, params, ports=ports, estimates=estimates, rig_path=rig_path,
                       progress=progress.step)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    m = result.metrics
    report.write_metrics_json(out / "metrics.json", m)
    images = [out / "bodies.png"]
    report.plot_body_errors(images[0], result.t_ref_s, result.bodies, m["estimator"],
                            title=f"{label}: each body against {Path(ref_path).name} ({m['estimator']})")
    if report.plot_joint_angles(out / "joints.png", result.t_ref_s, result.joints, m["estimator"],
                                title=f"{label}: joint angles, IMU ({m['estimator']}) and reference"):
        images.append(out / "joints.png")
    report.write_rig_html(out / "report.html", m, images, title=f"imurig check --rig: {label}")
    progress.step("report written")
    return result


def _run_rig(args, params, outdir: Path, pairs) -> int:
    ports, estimates = _rig_inputs(args)
    items = list(args.imu)
    folders = [i for i in items if "=" not in i and Path(i).is_dir()]
    if not folders:
        if not args.reference and len(items) == 1 and Path(items[0]).suffix.lower() == ".mcap":
            from imurig.rig.check.recorded_reference import has_recorded_reference

            if has_recorded_reference(items[0]):        # the reference a session recorded beside the IMUs
                args.reference = items[0]
        if not args.reference:
            raise InputError("a rig check needs --reference (markers, or a reference CSV of NAME_q* columns)")
        if args.scheduler:
            raise InputError(f"--scheduler {args.scheduler}: is for a folder of recordings; one rig check is run "
                             f"here (leave out --scheduler)")
        result = _check_rig_and_report(items, args.reference, params, str(outdir), args.rig, True, ports, estimates)
        m = result.metrics
        worst = max(m["bodies"].items(), key=lambda kv: kv[1]["rmse_total_deg"] or 0.0)
        joints = ", ".join(f"{c} {j['rmse_deg']:.2f}°" for c, j in m["joints"].items()) or "none"
        return _finish(result, f"rig offset {m['time_offset_s'] * 1e3:.2f} ms; {len(m['bodies'])} bodies, "
                               f"{m['estimator']} RMSE {m['rmse_total_deg']:.3f}° (worst {worst[0]} "
                               f"{worst[1]['rmse_total_deg']:.3f}°); joints {joints}; wrote {outdir / 'report.html'}",
                       args.json)
    if len(items) != len(folders) or estimates:
        raise InputError("a rig batch takes folders of recordings only (no SENSOR=PATH, no --estimate)")
    return _run_batch(_batch_jobs(args, params, outdir, pairs), outdir, args)


def _cell(value):
    """A summary value: the metrics come as ``metrics.json`` holds them (NaN and inf as None), written nan."""
    return float("nan") if value is None else value


def _write_summary(outdir: Path, results: list, as_json: bool, refs: dict[str, str] | None = None) -> int:
    from imurig.cli.report import jsonable, write_summary_html

    refs = refs or {}
    outdir.mkdir(parents=True, exist_ok=True)
    header = ["imu", "estimator", *SUMMARY_KEYS, "time_offset_s", "misalignment_deg", "error", "warnings"]
    rows, html_rows = [], []
    for imu_path, m, err in results:
        if m is None:
            rows.append([imu_path, "", *[""] * len(SUMMARY_KEYS), "", "", err, ""])
            html_rows.append({"log": Path(imu_path).name, "reference": Path(refs.get(imu_path, "")).name,
                              "error": err, "warnings": []})
            continue
        warnings = " | ".join(m.get("warnings", []))
        mis = m.get("misalignment_deg", "")
        for name, e in m["estimators"].items():
            rows.append([imu_path, name, *[_cell(e[k]) for k in SUMMARY_KEYS], _cell(m["time_offset_s"]),
                         _cell(mis), "", warnings])
        html_rows.append({"log": Path(imu_path).name, "reference": Path(refs.get(imu_path, m["reference"])).name,
                          "estimator": m["estimator"], **{k: m.get(k) for k in ("rmse_total_deg", "rmse_heading_deg",
                                                                               "rmse_inclination_deg",
                                                                               "time_offset_s")},
                          "max_total_deg": m["estimators"][m["estimator"]]["max_total_deg"],
                          "warnings": m.get("warnings", []),
                          "report": f"{Path(imu_path).stem}/report.html"})
    with open(outdir / "summary.csv", "w", newline="") as f:
        csv.writer(f).writerows([header, *rows])
    write_summary_html(outdir / "summary.html", html_rows)
    widths = [max(len(Path(r[0]).name) for r in rows), 10]
    print(f"{'imu':<{widths[0]}} {'estimator':<10} {'total°':>8} {'heading°':>9} {'incl°':>7} {'drift°/min':>10} "
          f"{'samples':>8}", file=sys.stderr)
    for r in rows:
        if r[-2]:                  # the error column (r[-3] is the misalignment, empty for a rig)
            print(f"{Path(r[0]).name:<{widths[0]}} error: {r[-2]}", file=sys.stderr)
            continue
        print(f"{Path(r[0]).name:<{widths[0]}} {r[1]:<10} {r[2]:8.3f} {r[3]:9.3f} {r[4]:7.3f} {r[6]:10.3f} "
              f"{r[7]:8d}", file=sys.stderr)
    for imu_path, m, _ in results:
        for w in (m or {}).get("warnings", []):
            print(f"{Path(imu_path).name}: warning: {w}", file=sys.stderr)
    print(f"imurig check: wrote {outdir / 'summary.csv'} and {outdir / 'summary.html'}", file=sys.stderr)
    if as_json:
        print(json.dumps(jsonable({Path(p).stem: m for p, m, _ in results if m is not None}), indent=2))
    failed = [r for r in results if r[2]]
    return 1 if failed else 0
