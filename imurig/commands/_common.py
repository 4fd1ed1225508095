"""Helpers the subcommands share: output files, parsing of vector options."""
from __future__ import annotations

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


def parse_sensor_ports(items: list[str]) -> dict[str, str]:
    """``--port`` values ``PORT`` or ``SENSOR=PORT`` -> {sensor id: port}, in order. A bare port's sensor id is its
    file name (``/dev/ttyUSB0`` -> ``ttyUSB0``)."""
    out: dict[str, str] = {}
    for item in items:
        sensor, sep, port = item.partition("=")
        if not sep:
            sensor, port = item.strip("/").rsplit("/", 1)[-1], item
        if not sensor or not port:
            raise InputError(f"--port {item!r}: give PORT or SENSOR=PORT")
        if sensor in out:
            raise InputError(f"--port: sensor {sensor!r} is given twice")
        out[sensor] = port
    if len(set(out.values())) != len(out):
        raise InputError("--port: the same port is given twice")
    return out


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


def port_settings(ports: list[str], baud: int | None, protocol: str, command: str) -> tuple[list, list]:
    """``[(port, baud, protocol)]`` for each port, detecting the baud (and protocol) where ``baud`` is None, and the
    detections made (``drivers.serial_source.BaudDetection``); each detection's note goes to stderr."""
    from drivers.serial_source import detect_baud

    settings, detections = [], []
    for port in ports:
        if baud is None:
            found = detect_baud(port, None if protocol == "auto" else protocol)
            print(f"imurig {command}: {found.note}", file=sys.stderr)
            if found.baud is None:
                raise InputError(f"{found.note}; give --baud and --protocol if you know them")
            settings.append((port, found.baud, found.protocol))
            detections.append(found)
        else:
            settings.append((port, baud, protocol))
    return settings, detections


def recording_metadata(settings: list, **extra: str) -> dict[str, str]:
    """The metadata a recording made by a command starts with: imurig version, host, command line, start time and
    the ports with their baud and protocol (comma-separated, in order)."""
    import shlex
    import socket
    import time

    from imurig import __version__

    return {"imurig_version": __version__, "host": socket.gethostname(),
            "command_line": shlex.join(["imurig", *sys.argv[1:]]),
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "ports": ",".join(p for p, _, _ in settings),
            "baud": ",".join(str(b) for _, b, _ in settings),
            "protocol": ",".join(p for _, _, p in settings), **extra}
