"""Helpers the subcommands share: output files, parsing of vector options."""
from __future__ import annotations

import errno
import os
import sys
from contextlib import contextmanager
from pathlib import Path

from imurig.errors import InputError


@contextmanager
def open_output(path: str | None):
    """A text file to write, or stdout when ``path`` is None or ``-``."""
    if path in (None, "-"):
        yield sys.stdout
        return
    p = Path(path)
    if p.parent and not p.parent.exists():
        raise InputError(f"{p}: folder {p.parent} does not exist")
    with open(p, "w", newline="") as f:
        yield f


def add_calibration_options(p, single: bool = True) -> None:
    """``--calibration [SENSOR=]RIG.toml`` (one sensor, ``single``) and ``--no-calibration``: which sensor
    calibration runs (``rig.calibrations``)."""
    if single:
        p.add_argument("--calibration", metavar="[SENSOR=]RIG.toml",
                       help="apply the sensor calibration of this rig file's [sensor.ID] table (SENSOR= picks one "
                            "of several); with --rig, the rig's own table applies without this")
    p.add_argument("--no-calibration", action="store_true",
                   help="apply no sensor calibration, whatever the rig file's [sensor.ID] tables say")


def chosen_calibration(args, rig, command: str):
    """(the calibration of a one-sensor command, or None; where it comes from): ``--no-calibration`` none,
    ``--calibration [SENSOR=]RIG.toml`` that table, else the ``--rig`` file's table of its sensor."""
    from imurig.rig.applied_calibration import calibration_from_file

    given = getattr(args, "calibration", None)
    if args.no_calibration:
        if given:
            raise InputError(f"imurig {command}: give --calibration or --no-calibration, not both")
        return None, "--no-calibration"
    if given:
        return calibration_from_file(given)
    sensor = rig.sensors[0] if rig is not None and len(rig.sensors) == 1 else None
    if sensor is not None and sensor in rig.calibrations:
        return rig.calibrations[sensor], f"{sensor} of {args.rig}"
    return None, ""


def add_overwrite_option(p, what: str = "the output") -> None:
    """``--overwrite``: the one switch that lets a command replace an existing output (see :func:`check_output`)."""
    p.add_argument("--overwrite", action="store_true", help=f"replace {what} if it exists (default: refuse)")


def check_output(path: str | None, option: str, *, folder: bool = False, suffixes: tuple[str, ...] = (),
                 overwrite: bool = False, example: str = "out", inputs=(), writes: tuple[str, ...] = (),
                 keep_partial: bool = False) -> Path | None:
    """Refuse a bad output path before any work is done, with one :class:`InputError` that names ``option``.

    The one rule for every command that writes: an output is never one of the command's ``inputs`` (paths; a
    ``SENSOR=PATH`` item counts as PATH, a folder as the files in it; compared as the same file, so links and
    relative paths count), with or without ``overwrite``; an existing output is replaced only with ``overwrite``
    (``--overwrite``). For a ``folder``, the files it would replace are ``writes`` (paths relative to it).

    A file (or, with ``folder``, a folder that is made if missing) is also refused when its parent folder is
    missing or is a file, when it cannot be written there (tried with a probe file: root passes ``os.access`` on a
    read-only file system), when it is a folder (a file where a folder is wanted), or when its suffix is not one
    of ``suffixes`` (lower case, with the dot). ``example`` is the file name a message suggests. None and ``-``
    (stdout) pass as None.

    The output is remembered (:data:`OUTPUTS`) so that a full disk while it is written removes what this run
    wrote of it (:func:`remove_partial_outputs`); ``keep_partial`` keeps it (a recording keeps every chunk).
    """
    if path in (None, "-"):
        return None
    text = str(path)
    p = Path(text)
    what = f"{option} {text}"
    sources = _input_files(inputs)
    if folder:
        if p.exists() and not p.is_dir():
            raise InputError(f"{what}: is a file, and a folder is wanted here; give a new or existing folder")
        for name in writes:
            _refuse_input(p / name, sources, what, f"would replace {p / name}, an input", "folder")
        if p.is_dir() and not overwrite:
            existing = [name for name in writes if (p / name).exists()]
            if existing:
                more = f" and {len(existing) - 1} more of its files" if len(existing) > 1 else ""
                raise InputError(f"{what}: holds {p / existing[0]}{more} from an earlier run; give another folder, "
                                 f"or --overwrite to replace them")
    else:
        if text.endswith(("/", "\\")) or p.is_dir():
            raise InputError(f"{what}: is a folder; give a file name such as {p / example}")
        _refuse_input(p, sources, what, "is an input of this command", "file")
        if suffixes and p.suffix.lower() not in suffixes:
            raise InputError(f"{what}: give a file ending in {' or '.join(suffixes)}")
        if p.exists() and not overwrite:
            raise InputError(f"{what}: already exists; give another {option}, or --overwrite to replace it")
    parent = p.parent
    ancestor = parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise InputError(f"{what}: {ancestor} is a file, not a folder")
    if not parent.exists():
        raise InputError(f"{what}: folder {parent} does not exist; make it first")
    target = p if folder and p.exists() else parent
    if not _writable(target) or (not folder and p.exists() and not os.access(p, os.W_OK)):
        raise InputError(f"{what}: cannot write in {target} (permission denied or a read-only file system); "
                         f"choose another folder")
    if not keep_partial:
        OUTPUTS.append(_Output(p, [p / name for name in writes] if folder else [p], folder))
    return p


def _writable(folder: Path) -> bool:
    import tempfile

    if not os.access(folder, os.W_OK | os.X_OK):
        return False
    try:
        with tempfile.TemporaryFile(dir=folder, prefix=".imurig-probe-"):
            return True
    except OSError:
        return False


def _input_files(inputs) -> list[Path]:
    """The files a command reads, from its input arguments (None skipped, ``SENSOR=PATH`` -> PATH, a folder -> the
    files in it)."""
    out: list[Path] = []
    for item in inputs:
        if item in (None, "", "-"):
            continue
        p = Path(str(item))
        if not p.exists() and "=" in str(item):
            p = Path(str(item).partition("=")[2])
        if p.is_dir():
            out += [f for f in sorted(p.iterdir()) if f.is_file()]
        else:
            out.append(p)
    return out


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:                         # one of them does not exist (yet)
        return os.path.abspath(a) == os.path.abspath(b)


def _refuse_input(p: Path, sources: list[Path], what: str, problem: str, kind: str) -> None:
    for source in sources:
        if _same_file(p, source):
            same = "" if str(source) == str(p) else f" ({source})"
            raise InputError(f"{what}: {problem}{same}; write to another {kind} (nothing was changed)")


class _Output:
    """An output of this run: its ``files`` (for a folder, those the command writes in it), and what was there
    before (to tell what the run wrote)."""

    def __init__(self, path: Path, files: list[Path], folder: bool) -> None:
        self.path, self.files, self.folder, self.existed = path, files, folder, path.exists()
        self.before = _snapshot(files)

    def written(self) -> list[Path]:
        """The files of this output the run made or changed."""
        return [f for f, st in _snapshot(self.files).items() if self.before.get(f) != st]


def _snapshot(files: list[Path]) -> dict[Path, tuple[int, int, int]]:
    out = {}
    for f in files:
        try:
            st = f.stat()
        except OSError:
            continue
        out[f] = (st.st_mtime_ns, st.st_size, st.st_ino)
    return out


#: the outputs :func:`check_output` passed in this run (``imurig.cli.main`` empties it at the start)
OUTPUTS: list[_Output] = []


def remove_partial_outputs() -> list[Path]:
    """Remove what this run wrote of its outputs (after a full disk: a cut file is worse than none), and the
    folders it made that are empty then; returns the files removed, the last written first."""
    written = sorted(((_snapshot([f]).get(f, (0,))[0], f) for out in OUTPUTS for f in out.written()), reverse=True)
    removed: list[Path] = []
    for _, f in written:
        try:
            f.unlink()
            removed.append(f)
        except OSError:
            pass
    for out in OUTPUTS:
        if out.folder and out.path.is_dir():       # the subfolders it made, and the folder if it made it
            made = {f.parent for f in out.files if f.parent != out.path}
            for d in sorted(made, key=lambda d: len(d.parts), reverse=True) + ([] if out.existed else [out.path]):
                try:
                    d.rmdir()
                except OSError:
                    pass
    OUTPUTS.clear()
    return removed


#: the errors of a device that has no room left (a full disk, a quota), and how a message says it
NO_ROOM = {errno.ENOSPC: "no space left on device", errno.EDQUOT: "disk quota exceeded",
           errno.EFBIG: "file too large for its file system"}


def no_room_error(exc: BaseException) -> OSError | None:
    """The OSError of a full disk behind ``exc`` (itself, or what it was raised from), else None."""
    while exc is not None:
        if isinstance(exc, OSError) and exc.errno in NO_ROOM:
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


def no_room_message(error: OSError) -> str:
    """After a full disk: remove what this run wrote of its outputs and say, in one line, which file could not be
    written (``error.filename``, else the output written last) and what to do."""
    removed = remove_partial_outputs()
    name = error.filename or (removed[0] if removed else None)
    where = f" writing {name}" if name else ""
    gone = "; the partial output was removed" if removed else ""
    return f"{NO_ROOM[error.errno]}{where}{gone}: free some space or write to another disk"


def require_display(command: str, picture_options: str) -> None:
    """Refuse, before any work, to open a window where there is no display to open it on: one line that says what
    works instead (``picture_options``: the command's offscreen options, e.g. ``--screenshot PNG or --movie MP4``).
    """
    from imurig.viz.offscreen import display_problem

    problem = display_problem()
    if problem:
        raise InputError(f"no display to open a window on ({problem}): give {picture_options} to render "
                         f"offscreen, run it in a desktop session, or under a virtual display: "
                         f"xvfb-run imurig {command} ...")


def parse_baud(text: str) -> int | None:
    """``--baud``: a positive line rate, or None for ``auto`` (detect it)."""
    if text == "auto":
        return None
    try:
        baud = int(text)
    except ValueError:
        baud = 0
    if baud <= 0:
        raise InputError(f"--baud takes a positive rate (e.g. 115200) or 'auto', got {text!r}")
    return baud


def parse_floats(text: str, count: int, option: str) -> list[float]:
    """``"1,2,3"`` -> floats, or an InputError naming the option and the expected form."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count:
        example = ",".join(["0"] * count)
        raise InputError(f"{option} takes {count} comma-separated numbers (e.g. {example}), got {text!r}")
    return values


def match_rig_sensors(given: dict[str, str], rig, rig_path: str | None,
                      by_name: dict[str, str] | None = None) -> dict[str, str]:
    """{rig sensor id: port} for a rig with several sensors: the ``--port SENSOR=PORT`` given, and for the others a
    port of ``by_name`` (name -> port) called like the sensor. Raises :class:`InputError` saying what to write."""
    sensors = rig.sensors
    unknown = [s for s in given if s not in sensors]
    if unknown:
        raise InputError(f"--port: {', '.join(unknown)} is not a sensor of {rig_path} (its sensors: "
                         f"{', '.join(sensors)}); write SENSOR=PORT")
    out = dict(given)
    for sensor in sensors:
        if sensor not in out and by_name and sensor in by_name and by_name[sensor] not in out.values():
            out[sensor] = by_name[sensor]
    missing = [s for s in sensors if s not in out]
    if missing:
        names = list(by_name.values()) if by_name else ["PORT"] * len(sensors)
        example = " ".join(f"--port {s}={n}" for s, n in zip(sensors, names))
        have = f"; the recording has {', '.join(by_name.values())}" if by_name else ""
        raise InputError(f"{rig_path}: no port for sensor(s) {', '.join(missing)}{have}: say which port drives "
                         f"which sensor, e.g. {example}")
    return {s: out[s] for s in sensors}


#: ``--port`` of the commands that read devices (live, record)
PORT_HELP = ("serial device (/dev/ttyUSB0, a udev symlink) or link: tcp://HOST:PORT (connects, reconnects), "
             "udp://[HOST]:PORT (listens), ble://ADDRESS or ble://NAME (Bluetooth LE); repeat for several sensors, "
             "as SENSOR=PORT to say which rig sensor it is (default sensor id: the device's file name, or udpPORT, "
             "tcpPORT, the BLE name); a link has no baud")


def sensor_ports_and_rig(port_args: list[str], rig_path: str | None) -> tuple[dict[str, str], object]:
    """``--port`` values and ``--rig`` of a command that reads serial ports into a rig: {sensor id: port} and the
    rig (None without a rig file). A rig with several sensors takes a port each (SENSOR=PORT, or ports named like
    its sensors); a rig with one sensor takes one port."""
    from imurig.drivers.ports import sensor_ports

    ports = sensor_ports(port_args)
    if not rig_path:
        return ports, None
    from imurig.rig.model import load_rig

    rig = load_rig(rig_path)
    if len(rig.sensors) > 1:
        ports = match_rig_sensors(ports, rig, rig_path)
    elif len(ports) > 1:
        raise InputError(f"{rig_path}: the rig has one sensor ({rig.sensors[0]}) and {len(ports)} ports are "
                         f"given; give one --port, or a rig with a sensor per port")
    return ports, rig


def add_estimator_options(p, bias_auto: str) -> None:
    """``--estimator`` and ``--bias`` of the view commands (live, replay); ``bias_auto`` says when auto finds it."""
    from imurig.rig.estimate.estimators import ALL_ESTIMATORS, AUTO_ESTIMATOR

    p.add_argument("--estimator", choices=(AUTO_ESTIMATOR, *ALL_ESTIMATORS), default=AUTO_ESTIMATOR,
                   help="orientation estimator: auto (default: vqf for a sensor with an accelerometer, which keeps "
                        "the inclination, and the joint heading in a rig with known joints; gyro for one without), "
                        "gyro (integration only, causal4 or the device's increments: drifts in all three axes), "
                        "vqf or fusion (need the accelerometer)")
    p.add_argument("--bias", default="auto", metavar="SPEC",
                   help=f"gyro bias subtracted before the estimator: auto (default: found from rest {bias_auto}), "
                        f"none, or X,Y,Z in rad/s")
