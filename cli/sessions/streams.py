"""What a session's rig stream is set up from: the stream's settings (``--estimator``, ``--bias``) and the
recording channels that drive the sensors of a replay (``--port``, ``--rig``). Shared by replay, live, record and
convert."""
from __future__ import annotations

from pathlib import Path

from imurig.errors import InputError


def stream_params(args, offline: bool):
    """The rig stream's settings from ``--estimator`` and ``--bias``."""
    from imurig.rig.estimate.bias import BiasSpec
    from imurig.rig.estimate.estimators import estimator_class
    from imurig.rig.stream import StreamParams

    estimator_class(args.estimator)        # a missing package is named before any work
    return StreamParams(estimator=args.estimator, bias=BiasSpec.parse(args.bias, offline=offline))


def sensor_channels(log: str, ports: list[str], rig, rig_path: str | None) -> dict[str, str | None] | None:
    """Sensor id -> recording channel to replay (one channel: ``{sensor: port or None}``), or None for every port
    of the recording, each its own sensor. Several channels replay together for several ``--port`` or a rig with
    several sensors. A rig's sensors take the ``--port SENSOR=PORT`` given, else the port a live recording names
    for them (its metadata), else the port named like them. Raises :class:`InputError` saying how to map what is
    missing."""
    from imurig.cli.commands._channels import rig_channels
    from imurig.cli.commands._common import parse_sensor_ports
    from imurig.drivers.capture import find_channel
    from imurig.drivers.recording import is_mcap, read_recording

    sensors = rig.sensors if rig is not None else ()
    given = parse_sensor_ports(ports)                  # checked as everywhere
    if len(sensors) == 1 and len(given) > 1:
        raise InputError(f"{rig_path}: the rig has one sensor ({sensors[0]}); give one --port, or a rig with a "
                         f"sensor per port")
    if not sensors and len(given) <= 1:
        return dict(given) or None                     # None: the recording's ports, each its own sensor
    mcap = Path(log).is_file() and is_mcap(log)
    if not mcap:
        if len(sensors) > 1 or len(given) > 1:
            raise InputError(f"{log}: a raw byte capture holds one port; several sensors need an .mcap recording")
        return {sensors[0]: next(iter(given.values()), None)}
    if len(sensors) == 1 and given:
        return {sensors[0]: next(iter(given.values()))}
    rec = read_recording(log, keep_decoded=False)
    if not sensors:
        given = {sensor: find_channel(rec, port, log) for sensor, port in given.items()}
        if len(set(given.values())) != len(given):
            raise InputError("--port: the same port drives two sensors")
        return given
    if not rec.raw:                                    # open_replay says what the file lacks
        return {s: None for s in sensors} if len(sensors) == 1 else {s: s for s in sensors}
    return rig_channels(rec, rig, given, rig_path)
