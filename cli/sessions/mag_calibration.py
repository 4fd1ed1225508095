"""``imurig calibrate --mag``: magnetometer hard and soft iron, ``m = S (m_raw - h)``, from recordings or live.

Offline (``imurig calibrate --mag REC|SENSOR=REC ... -o RIG.toml``): each input's magnetometer samples are fitted
(:mod:`imurig.rig.calibration.magnetometer`) and judged (:mod:`imurig.rig.calibration.coverage`); every input is
checked before anything is written, and one that fails (no magnetometer, too little coverage, a disturbed field)
stops the command in one line with nothing written.

Live (``imurig calibrate --mag --port [SENSOR=]PORT [--duration S] -o RIG.toml``): the port is read by the live
source (``drivers.serial_source.SerialSource``) while the view (``viz.mag_sphere``) shows the measured directions
on a sphere, the direction cells seen and missing, and the coverage line (score, missing directions, fit residual,
norm spread), refitted every :data:`REFIT_S`. ``q``, closing the window, Ctrl-C or ``--duration`` stop it; the
calibration of everything read is then judged and written, or refused as offline. ``--screenshot PNG`` renders
offscreen (needs ``--duration``) and saves the last frame.

The output is a rig file: ``--rig`` with the sensors' ``[sensor.ID]`` tables set (their accelerometer and gyro
parts kept), or a one-sensor rig; ``--fusion FILE`` also writes x-io Fusion's ``softIronMatrix`` and
``hardIronOffset`` (``.json``, or C for ``.h``/``.c``). The unit of ``h`` (``mag_unit``) is the samples'.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from imurig.errors import InputError

#: seconds between two refits of the live view
REFIT_S = 1.0
#: the live loop's pause between frames, s
FRAME_S = 1.0 / 30.0
#: live: the first samples looked at (for at most this long, s) before the window opens: without a field, stop
FIRST_SAMPLES = 20
FIRST_SAMPLES_S = 2.0
FUSION_SUFFIXES = (".json", ".h", ".c")
SCREENSHOT_SUFFIXES = (".png", ".jpg", ".jpeg")


def _say(text: str) -> None:
    print(f"imurig calibrate: {text}", file=sys.stderr)


def check_mag_arguments(args) -> list[str]:
    """The checks of ``imurig calibrate --mag``'s options that need no file (one line each, before any work);
    returns the input files the outputs must not overwrite."""
    if args.accel or args.gyro:
        raise InputError("--mag runs on its own; calibrate --accel/--gyro in a second call on the rig it writes")
    if args.port and args.imu:
        raise InputError("give the recording(s) to calibrate from, or --port to calibrate live, not both",
                         param="port")
    if not args.port and not args.imu:
        raise InputError("give the recording(s) to calibrate the magnetometer from (REC or SENSOR=REC), or "
                         "--port PORT to calibrate live", param="imu")
    if args.port and len(args.port) != 1:
        raise InputError(f"--mag calibrates one live sensor at a time; got {len(args.port)} --port options",
                         param="port")
    if args.duration_s is not None and args.duration_s <= 0:
        raise InputError(f"--duration must be > 0 s, got {args.duration_s:g}", param="duration_s")
    if args.screenshot and args.port and args.duration_s is None:
        raise InputError("--screenshot needs --duration S (how long to read before the picture)",
                         param="duration_s")
    inputs = [*args.imu, *([args.rig] if args.rig else [])]
    return [i.partition("=")[2] if "=" in i else i for i in inputs]


def run_mag_calibration(args, *, out: Path, fusion: Path | None, shot: Path | None, baud: int | None) -> int:
    """Run ``imurig calibrate --mag`` once the command has checked its options (:func:`check_mag_arguments`) and
    outputs (``out`` the rig file, ``fusion`` Fusion's constants, ``shot`` the picture, each None when not asked;
    ``baud`` live: None to detect); returns the exit status."""
    from imurig.rig.model import load_rig

    rig = load_rig(args.rig) if args.rig else None
    options = {"shape": args.soft_iron, "field_norm": args.field_norm}
    if not args.port:
        results = _offline(args, rig, options, shot)
        _write(results, rig, out, fusion, ", ".join(args.imu), args)
        return 0
    from imurig.cli.signals import StopSignals

    with StopSignals() as stops:
        results = _live(args, rig, options, shot, stops, baud)
        _write(results, rig, out, fusion, f"port {args.port[0]}", args)
    # stopped by Ctrl-C (or SIGTERM) the calibration is written all the same; the exit status says how it ended
    # (130, 143), as imurig record's and live's do
    return stops.end(0)


# -- inputs ---------------------------------------------------------------------------------------------------------
def _sensor_for(given: str | None, rig, fallback: str, where: str) -> str:
    """The sensor id an input calibrates: the one given, the rig's only sensor, or the samples' own."""
    if given:
        if rig is not None and given not in rig.sensors:
            raise InputError(f"{where}: sensor {given!r} is not in the rig ({', '.join(rig.sensors)})", param="imu")
        return given
    if rig is not None:
        if len(rig.sensors) == 1:
            return rig.sensors[0]
        if fallback in rig.sensors:
            return fallback
        raise InputError(f"{where}: say which of the rig's sensors it is ({', '.join(rig.sensors)}): "
                         f"SENSOR={where}", param="imu")
    return fallback or "imu"


def _judge(mag, unit: str, accel, options: dict, where: str, shown=None):
    """``(fit, coverage)`` of the samples, or :class:`InputError` (one line, nothing written); ``shown(fit,
    coverage)`` is called first (the live view's last picture), refused or not."""
    import numpy as np

    from imurig.rig.calibration.coverage import assess, check_coverage

    if mag is None or not np.isfinite(np.asarray(mag, dtype=float)).all(axis=1).any():
        raise InputError(f"{where}: the sensor has no magnetometer samples (it sends gyro and accelerometer "
                         f"only); enable its magnetometer output or give a sensor with one; nothing written")
    if options.get("shape") == "full" and accel is None:
        raise InputError(f"{where}: --soft-iron full needs the accelerometer samples (the field's dip fixes the "
                         f"rotation), which this input lacks; give --soft-iron symmetric", param="soft_iron")
    fit, cov = assess(mag, unit, where=where, accel_m_s2=accel, **options)
    if shown is not None:
        shown(fit, cov)
    check_coverage(cov, where)
    return fit, cov


def _offline(args, rig, options: dict, shot) -> dict:
    from imurig.drivers.inputs import open_samples

    results: dict = {}
    first = None
    for item in args.imu:
        given, _, path = item.rpartition("=") if "=" in item else ("", "", item)
        block = open_samples(path, args.protocol)
        for note in block.notes:
            _say(f"{path}: {note}")
        sensor = _sensor_for(given, rig, block.sensor_id or Path(path).stem, path)
        if sensor in results:
            raise InputError(f"sensor {sensor!r} is given twice", param="imu")
        accel = block.accel_m_s2 if options.get("shape") == "full" else None
        fit, cov = _judge(block.mag, block.mag_unit, accel, options, f"{path} (sensor {sensor})")
        results[sensor] = (fit, cov)
        first = first or block
        _report(sensor, fit, cov)
    if shot is not None:                     # the first input's coverage
        fit, cov = next(iter(results.values()))
        _picture(first.mag, fit, cov, shot)
    return results


def _picture(mag, fit, cov, shot) -> None:
    from imurig.rig.calibration.coverage import CELL_DIRECTIONS, MIN_CELL_SAMPLES, field_directions
    from imurig.viz.mag_sphere import new_view

    view = new_view(CELL_DIRECTIONS, off_screen=True)
    view.update(field_directions(mag, fit), cov.cell_counts >= MIN_CELL_SAMPLES, _hud(cov))
    view.plotter.show(auto_close=False)
    view.plotter.screenshot(str(shot))
    view.plotter.close()
    _say(f"wrote {shot}")


def _hud(cov, extra: str = "") -> str:
    lines = cov.summary().split("; ")
    out = [lines[0]]
    missing = lines[1] if len(lines) > 1 else ""
    # the missing list wraps at about ten names a line (26 at most)
    names = missing.removeprefix("missing: ").split(", ")
    for i in range(0, len(names), 10):
        out.append(("missing: " if i == 0 else "         ") + ", ".join(names[i:i + 10]))
    out.extend(lines[2:])
    if extra:
        out.append(extra)
    return "\n".join(out)


# -- live -----------------------------------------------------------------------------------------------------------
def _live(args, rig, options: dict, shot, stops, baud: int | None) -> dict:
    import numpy as np

    from imurig.drivers.serial_source import SerialSource
    from imurig.rig.calibration.coverage import CELL_DIRECTIONS, MIN_CELL_SAMPLES, assess, field_directions
    from imurig.viz.mag_sphere import new_view

    given, _, port = args.port[0].rpartition("=") if "=" in args.port[0] else ("", "", args.port[0])
    src = SerialSource(port, baud, args.protocol or "auto", sensor_id=given or None)
    sensor = _sensor_for(given, rig, src.sensor_id, port)
    view = None
    chunks: list = []
    accel_chunks: list = []
    unit = ""
    samples_seen = 0
    src.detect(report=_say)
    if src.detection is not None:
        _say(src.detection.note)
    try:
        # reading starts first (the window takes a second or more to set up; the queue keeps what comes)
        src.start()
        stops.defer()              # from here Ctrl-C stops reading and the calibration is judged and written
        t_end = None if args.duration_s is None else time.monotonic() + args.duration_s

        def take(got) -> None:
            nonlocal samples_seen, unit
            samples_seen += len(got)
            rows = [s for s in got if s.mag is not None]
            if rows:
                unit = unit or rows[0].mag_unit
                chunks.append(np.array([s.mag for s in rows], dtype=np.float64))
                accel_chunks.append(np.array([s.accel_m_s2 if s.accel_m_s2 is not None else (np.nan,) * 3
                                              for s in rows], dtype=np.float64))

        # A sensor without a magnetometer is told at once, before the window opens: its first samples say so.
        t_first = time.monotonic() + FIRST_SAMPLES_S
        while samples_seen < FIRST_SAMPLES and time.monotonic() < t_first and src.running:
            take(src.drain())
            time.sleep(0.02)
        if samples_seen and not chunks:
            raise InputError(f"{port} (sensor {sensor}): the sensor has no magnetometer samples (its "
                             f"{samples_seen} first samples carry none); enable its magnetometer output or give "
                             f"a sensor with one; nothing written")
        view = new_view(CELL_DIRECTIONS, off_screen=shot is not None)
        view.plotter.show(interactive_update=True, auto_close=False)
        last_fit = -np.inf
        while True:
            take(src.drain())
            now = time.monotonic()
            if chunks and now - last_fit >= REFIT_S:
                mag = np.concatenate(chunks)
                chunks = [mag]
                fit, cov = assess(mag, unit, where=port, **options)
                took = time.monotonic() - now
                view.update(field_directions(mag, fit), cov.cell_counts >= MIN_CELL_SAMPLES,
                            _hud(cov, f"{sensor} on {port}: {len(mag)} samples with field, {took:.2f} s a fit"))
                # a long session's fit takes longer: refit at most a third of the time, the view stays live
                last_fit = now + max(0.0, 3.0 * took - REFIT_S)
            view.plotter.update(1, force_redraw=True)
            if (stops.stopped or view.quit_requested or _closed(view.plotter)
                    or (t_end is not None and now >= t_end) or not src.running):
                break
            time.sleep(FRAME_S)
    finally:
        src.stop()
    take(src.drain())                  # what was queued when it stopped
    if src.status.failure:
        _say(f"{port}: {src.status.failure}")
    if samples_seen == 0:
        raise InputError(f"{port}: no samples arrived; check the port, --baud and --protocol; nothing written",
                         param="port")
    mag = np.concatenate(chunks) if chunks else None
    accel = np.concatenate(accel_chunks) if accel_chunks and options.get("shape") == "full" else None

    def shown(last_fit, last_cov) -> None:
        if shot is None:
            return
        view.update(field_directions(mag, last_fit), last_cov.cell_counts >= MIN_CELL_SAMPLES,
                    _hud(last_cov, f"{sensor} on {port}: stopped"))
        view.plotter.render()
        view.plotter.screenshot(str(shot))
        _say(f"wrote {shot}")

    try:
        fit, cov = _judge(mag, unit, accel, options, f"{port} (sensor {sensor})", shown)
    finally:
        if view is not None and not _closed(view.plotter):
            view.plotter.close()
    _report(sensor, fit, cov)
    return {sensor: (fit, cov)}


def _closed(pl) -> bool:
    return pl.render_window is None or getattr(pl, "_closed", False)


# -- output ---------------------------------------------------------------------------------------------------------
def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:+.3f}" for x in v) + "]"


def _report(sensor: str, fit, cov) -> None:
    _say(f"{sensor}: m = S (m_raw - h), h = {_fmt(fit.hard_iron)} {fit.mag_unit}, S = "
         f"[{', '.join(_fmt(r) for r in fit.soft_iron)}] ({fit.shape}), field {fit.field_norm:.3f} {fit.mag_unit}")
    _say(f"{sensor}: norm spread {100 * fit.raw_norm_spread:.1f} % raw -> {100 * fit.norm_spread:.1f} % corrected "
         f"(residual {fit.residual:.3f} {fit.mag_unit}, {fit.n_samples} samples fitted); {cov.summary()}")


def _write(results: dict, rig, out, fusion, label: str, args) -> None:
    from imurig.rig.calibration.magnetometer import fusion_c, fusion_json
    from imurig.rig.model import default_rig, dump_rig, pointers_rig
    from imurig.rig.estimate.sensor_calibration import SensorCalibration

    if fusion is not None and len(results) != 1:
        raise InputError(f"--fusion writes one sensor's constants; {len(results)} sensors were calibrated "
                         f"({', '.join(results)}): calibrate them one at a time", param="fusion")

    if rig is None:
        rig = default_rig(next(iter(results))) if len(results) == 1 else pointers_rig(list(results))
    calibrations = dict(rig.calibrations)
    for sensor, (fit, _) in results.items():
        old = calibrations.get(sensor, SensorCalibration())
        calibrations[sensor] = replace(old, mag_unit=fit.mag_unit, mag_hard_iron=fit.hard_iron.copy(),
                                       mag_soft_iron=fit.soft_iron.copy())
    header = (f"Magnetometer calibrated by imurig calibrate --mag from {label}\n(m = S (m_raw - h); "
              + "; ".join(f"{s}: norm spread {100 * f.raw_norm_spread:.1f} % -> {100 * f.norm_spread:.1f} %, "
                          f"coverage {100 * c.score:.0f} %" for s, (f, c) in results.items()) + ")")
    text = dump_rig(replace(rig, calibrations=calibrations), header)
    fusion_text = None
    if fusion is not None:
        fit = next(iter(results.values()))[0]
        fusion_text = fusion_json(fit) if fusion.suffix.lower() == ".json" else fusion_c(fit)
    out.write_text(text)
    _say(f"wrote {out}")
    if fusion_text is not None:
        fusion.write_text(fusion_text)
        _say(f"wrote {fusion} (x-io Fusion softIronMatrix, hardIronOffset)")
    if args.json:
        from imurig.cli.report import jsonable

        print(json.dumps(jsonable({s: {"fit": f.as_dict(), "coverage": c.as_dict()}
                                   for s, (f, c) in results.items()}), indent=2))
