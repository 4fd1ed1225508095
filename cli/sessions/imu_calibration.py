"""``imurig calibrate --accel|--gyro IMU... -o RIG_OUT.toml``: accelerometer and gyroscope calibration written as
``[sensor.ID]`` tables.

Reads each sensor's samples (one file, ``SENSOR=PATH`` each, or with ``--rig`` one recording with a port per
sensor), finds the rest phases and distinct static poses (:mod:`imurig.rig.calibration.static_poses`), fits
(:mod:`imurig.rig.calibration.accelerometer`, :mod:`imurig.rig.calibration.gyroscope`) every sensor before
anything is written, and writes the rig (the given ``--rig``, or a one-sensor rig) with the new parts merged into
the sensor's table. Any bad input (no accelerometer, a sensor that never rests, too few poses) is one error line
and nothing is written.
"""
from __future__ import annotations

import json
import sys
from dataclasses import replace


def _inputs(args):
    """``(rig, {sensor: block}, label, {sensor: path})`` for the positional IMU inputs (a sensor of a recording
    with several ports has no path of its own)."""
    from imurig.drivers.inputs import open_samples
    from imurig.errors import InputError
    from imurig.rig.model import default_rig, load_rig, pointers_rig

    if not args.imu:
        raise InputError("give the recording(s) to calibrate from: one file, or SENSOR=PATH for each sensor",
                         param="imu")
    if args.rig:
        from imurig.drivers.ports import sensor_ports
        from imurig.rig.imu_inputs import load_rig_imus

        rig = load_rig(args.rig)
        blocks, notes, label = load_rig_imus(rig, args.imu, args.protocol,
                                             sensor_ports(args.port) if args.port else None)
        for note in notes:
            print(f"imurig calibrate: {note}", file=sys.stderr)
        files = {s: p for s, _, p in (i.partition("=") for i in args.imu) if p}
        return rig, blocks, label, files or {s: args.imu[0] for s in blocks if len(blocks) == 1}
    pairs = [i.partition("=") for i in args.imu]
    if len(args.imu) == 1 and not pairs[0][1]:
        block = open_samples(args.imu[0], args.protocol)
        sensor = block.sensor_id or "imu"
        return default_rig(sensor), {sensor: block}, args.imu[0], {sensor: args.imu[0]}
    if any(not sep or not s or not p for s, sep, p in pairs):
        raise InputError(f"give one file, or SENSOR=PATH for each sensor; got {', '.join(args.imu)}", param="imu")
    blocks = {s: open_samples(p, args.protocol) for s, _, p in pairs}
    return pointers_rig(list(blocks)), blocks, ", ".join(args.imu), {s: p for s, _, p in pairs}


def run_imu_calibration(args, out) -> int:
    """Fit and write (module docstring) to ``out``, the output path the command has checked."""
    from imurig.errors import InputError
    from imurig.rig.calibration.accelerometer import STANDARD_GRAVITY_M_S2, fit_accelerometer
    from imurig.rig.calibration.gyroscope import fit_gyroscope
    from imurig.rig.calibration.static_poses import find_rest_phases, group_poses, no_rest_error
    from imurig.rig.model import dump_rig

    if args.gyro_scale != "none" and not args.gyro:
        raise InputError(f"--gyro-scale {args.gyro_scale} fits the gyroscope: give --gyro too", param="gyro_scale")
    if not args.accel and (args.gravity_m_s2 is not None or args.accel_method is not None):
        raise InputError("--gravity and --accel-method are for the accelerometer: give --accel too")
    mounts = [f for f, on in (("--static", args.static_s), ("--no-static", args.no_static),
                              ("--no-hinges", args.no_hinges)) if on]
    if mounts:
        raise InputError(f"{', '.join(mounts)}: for the mounts, not for --accel/--gyro (the sensor calibration "
                         f"finds its own rest phases)")
    gravity = STANDARD_GRAVITY_M_S2 if args.gravity_m_s2 is None else args.gravity_m_s2
    if not 9.7 < gravity < 9.9:
        raise InputError(f"--gravity {gravity:g}: the local gravity is 9.78 to 9.84 m/s² on the Earth's surface; "
                         f"give it in m/s²")
    rig, blocks, label, files = _inputs(args)
    calibrations = dict(rig.calibrations)
    report: dict = {}
    lines: list[str] = []
    for sensor, block in blocks.items():
        where = f"sensor {sensor} ({label})"
        need_accel = args.accel or args.gyro_scale == "poses"
        if need_accel and block.accel_m_s2 is None:
            what = "--accel" if args.accel else "--gyro-scale poses"
            raise InputError(f"{where}: no accelerometer in its samples; {what} needs one", param="imu")
        phases = find_rest_phases(block, require_accel=need_accel)
        if not phases:
            raise no_rest_error(where)
        cal = calibrations.get(sensor)
        report[sensor] = {"rest_phases": len(phases)}
        if args.accel:
            poses = group_poses(phases)
            fit = fit_accelerometer(poses, gravity, method=args.accel_method or "auto", source=where)
            cal = fit.calibration(cal)
            lines.append(f"{sensor}: {len(phases)} rest phase(s), {len(poses)} distinct pose(s): "
                         + "; ".join(p.label() for p in poses))
            lines.append(f"{sensor}: {fit.summary()}")
            lines += [f"{sensor}: warning: {w}" for w in fit.warnings]
            report[sensor]["accel"] = fit.as_dict()
        if args.gyro:
            q_ref = None
            if args.gyro_scale == "reference":
                q_ref = _broad_reference(sensor, files.get(sensor), block)
            gfit = fit_gyroscope(block, phases, poses_scale=args.gyro_scale == "poses", q_reference=q_ref,
                                 accel=cal, source=where)
            cal = gfit.calibration(cal)
            lines.append(f"{sensor}: {gfit.summary()}")
            report[sensor]["gyro"] = gfit.as_dict()
        calibrations[sensor] = cal
    for line in lines:                            # every sensor fitted: only now say it and write
        print(f"imurig calibrate: {line}", file=sys.stderr)
    parts = [p for p, on in (("accel", args.accel), ("gyro", args.gyro)) if on]
    header = f"Calibrated by imurig calibrate {' '.join('--' + p for p in parts)} from {label}"
    out.write_text(dump_rig(replace(rig, calibrations=calibrations), header))
    tables = ", ".join(f"[sensor.{s}]" for s in blocks)
    print(f"imurig calibrate: wrote {out} ({tables}: {' and '.join(parts)})", file=sys.stderr)
    if args.json:
        from imurig.cli.report import jsonable

        print(json.dumps(jsonable(report), indent=2))
    return 0


def _broad_reference(sensor: str, path: str | None, block):
    """The optical orientation of the BROAD trial that is the sensor's file (``--gyro-scale reference``)."""
    from pathlib import Path

    from imurig.drivers.broad import is_broad, read_broad
    from imurig.errors import InputError

    if path is None or not Path(path).is_file() or not is_broad(path):
        raise InputError(f"sensor {sensor}: --gyro-scale reference needs a BROAD trial (.hdf5: its optical "
                         f"orientation is the reference); got {path or 'a recording of several ports'}",
                         param="gyro_scale")
    trial = read_broad(path)
    if len(trial.opt_quat) != len(block.t_s):
        raise InputError(f"{path}: its reference and IMU rows differ in number", param="gyro_scale")
    return trial.opt_quat
