"""A rig's IMU inputs: each sensor's samples, from one recording with a port per sensor or one file per sensor.

What the rig check, the sensor-to-segment calibration and the export read before they pose anything.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from imurig.drivers.ports import default_sensor_id
from imurig.drivers.sample import SampleBlock
from imurig.errors import InputError
from imurig.rig.model import Rig


def parse_imu_inputs(items: list[str] | tuple[str, ...]) -> tuple[Path | None, dict[str, Path]]:
    """``IMU...`` of a rig check: one recording of several ports (``(path, {})``) or ``SENSOR=PATH`` items
    (``(None, {sensor: path})``). Raises :class:`InputError` for a mix or a repeated sensor."""
    items = list(items)
    pairs = [i for i in items if "=" in i]
    if not pairs:
        if len(items) != 1:
            raise InputError(f"a rig check takes one recording with a port per sensor, or SENSOR=PATH for each "
                             f"sensor; got {len(items)} paths ({', '.join(items)})", param="imu")
        return Path(items[0]), {}
    if len(pairs) != len(items):
        raise InputError(f"give every IMU of a rig as SENSOR=PATH (or one recording); got {', '.join(items)}",
                         param="imu")
    out: dict[str, Path] = {}
    for item in pairs:
        sensor, _, path = item.partition("=")
        if not sensor or not path:
            raise InputError(f"{item!r}: write SENSOR=PATH", param="imu")
        if sensor in out:
            raise InputError(f"sensor {sensor!r} is given twice", param="imu")
        out[sensor] = Path(path)
    return None, out


def load_rig_imus(rig: Rig, items: list[str] | tuple[str, ...], protocol: str | None = None,
                  ports: dict[str, str] | None = None) -> tuple[dict[str, SampleBlock], list[str], str]:
    """Each rig sensor's samples on the rig's IMU time line: ``({sensor: block}, notes, label)``.

    One recording: a port per sensor (``ports`` sensor -> port, else the port named like the sensor), each device
    clock mapped to the recording's receive clock (``drivers.sources.open_replay``). ``SENSOR=PATH`` items: each
    file as ``drivers.inputs.open_samples`` reads it, on its own time base (one clock for all, e.g. one logger).
    Sensors of the rig given no input are left out (their bodies are not scored; a note says so).
    """
    from imurig.drivers.inputs import open_samples
    from imurig.drivers.samples_csv import check_csv_seconds

    recording, files = parse_imu_inputs(items)
    notes: list[str] = []
    if recording is not None:
        from imurig.drivers.capture import open_captures
        from imurig.drivers.recording import is_mcap
        from imurig.drivers.sources import open_replay

        if not recording.is_file():
            raise InputError(f"{recording}: no such IMU file", param="imu")
        if not is_mcap(recording):
            raise InputError(f"{recording}: a rig check needs an .mcap recording with a port per sensor, or "
                             f"SENSOR=PATH for each sensor", param="imu")
        names = {default_sensor_id(c.port): c.port for c in open_captures(recording)}
        channels: dict[str, str] = {}
        for s in rig.sensors:
            if ports and s in ports:
                channels[s] = ports[s]
            elif s in names:
                channels[s] = names[s]
        if not channels:
            raise InputError(f"{recording}: none of its ports ({', '.join(names)}) is named like a sensor of the rig "
                             f"({', '.join(rig.sensors)}); say which port drives which sensor (port SENSOR=PORT)",
                             param="port")
        replay = open_replay(recording, channels, protocol)
        blocks = {}
        for s, ch in replay.channels.items():
            blocks[s] = replace(ch.block, t_s=np.asarray(ch.to_host(ch.block.t_s), dtype=np.float64))
            notes += list(ch.capture.notes)
        label = str(recording)
    else:
        unknown = [s for s in files if s not in rig.sensors]
        if unknown:
            raise InputError(f"{', '.join(unknown)}: not a sensor of the rig (its sensors: {', '.join(rig.sensors)})",
                             param="imu")
        blocks = {}
        for s, path in files.items():
            block = open_samples(path, protocol)
            check_csv_seconds(path, block.t_s)
            blocks[s] = block
            notes += list(block.notes)
        label = ", ".join(f"{s}={p}" for s, p in files.items())
    left = [s for s in rig.sensors if s not in blocks]
    if left:
        notes.append(f"no IMU input for sensor(s) {', '.join(left)}: their bodies are not scored")
    return {s: blocks[s] for s in rig.sensors if s in blocks}, notes, label
