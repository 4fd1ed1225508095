"""The reference a session recorded beside the IMUs (``/reference/frames``, :mod:`imurig.drivers.reference.record`)
as the reference of ``imurig check REC.mcap``: no separate file, and a clock that is already shared.

Each mocap frame was stamped with its host receive time on the recording's clock, the clock the IMU's raw reads
are stamped with; the check times a frame by its mocap time put on that clock by the lower envelope of receive
minus mocap time (:func:`recorded_frames`), so that the process's own delays in receiving do not move the fit.
The check scores the IMU on its own device clock, so each frame's time is put on it through the IMU channel's own
map (``drivers.sources.decode_channels``: device time -> receive time, the minimum of receive minus device time
over windows), inverted. What the check's clock search then finds is what is left:
the reference's transport latency (mocap frame -> received) beyond the IMU's, a few milliseconds, not the
unrelated origins of two capture clocks.

The cluster is the recording's labelled markers (the ``markers`` given, else all of them; the technical frame as
for a marker file, ``reference.marker_reference``), or, when it has no markers, its one 6DOF body.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from imurig import quat
from imurig.errors import InputError


def has_recorded_reference(path: str | Path) -> bool:
    """True when ``path`` is an MCAP recording that holds reference frames (a quick look at its channels)."""
    from imurig.drivers.recording import is_mcap

    path = Path(path)
    if not (path.is_file() and path.suffix.lower() == ".mcap" and is_mcap(path)):
        return False
    return _frames_topic_in(path)


def _frames_topic_in(path: Path) -> bool:
    from imurig.drivers.recording import read_recording
    from imurig.drivers.reference.record import FRAMES_TOPIC

    rec = read_recording(path, keep_decoded=False)
    info = rec.channels.get(FRAMES_TOPIC)
    return info is not None and info.messages > 0


def recorded_frames(rec) -> list:
    """The recording's reference frames (``ReferenceFrame``) with their times on the recording's clock:
    ``[(time_ns, frame)]``. A frame's time is its mocap time put on the receive clock by the lower envelope of
    receive minus mocap time (``drivers.clockmap.offline_clock_map``), as the live view times them, not its receive
    time: a busy ``imurig live`` process delays the receive times (median 4 ms, p99 32 ms measured on loopback), and
    a mount and clock offset fitted on them would move with the machine's load; the mocap clock is even. Frames
    without a mocap time keep their receive time."""
    from imurig.drivers.clockmap import offline_clock_map
    from imurig.drivers.reference.record import FRAMES_TOPIC, frame_from_json

    stored = [(t, frame_from_json(data)) for t, data in rec.other.get(FRAMES_TOPIC, ())]
    if not stored:
        return stored
    t_rx_s = np.array([t for t, _ in stored], dtype=np.int64) * 1e-9
    t_mocap_s = np.array([f.mocap_time_s for _, f in stored], dtype=np.float64)
    ok = np.isfinite(t_mocap_s)
    if not ok.any():
        return stored
    t_s = t_rx_s.copy()
    t_s[ok] = offline_clock_map(t_mocap_s[ok], t_rx_s[ok])(t_mocap_s[ok])
    return [(int(round(x * 1e9)), f) for x, (_, f) in zip(t_s, stored)]


def _device_times(host_s: np.ndarray, to_host) -> np.ndarray:
    """Device times whose receive times are ``host_s``: ``to_host`` inverted (its offset varies slowly, so a few
    fixed-point steps converge to float precision)."""
    t = np.asarray(host_s, dtype=np.float64).copy()
    for _ in range(6):
        t = host_s - (to_host(t) - t)
    return t


def imu_clock_of(path: str | Path, port: str | None = None, protocol: str | None = None):
    """``(receive-time origin ns, device -> receive map)`` of the recording's IMU channel ``port`` (the only one
    when None; with several, the first, said in the note)."""
    from imurig.drivers.capture import open_captures
    from imurig.drivers.sources import decode_channels

    caps = open_captures(path, [port] if port else None)
    raw = caps[0].recording.raw
    t0 = min(raw[c.port][0][0] for c in caps if raw[c.port])
    channel = decode_channels(path, {"imu": caps[0]}, protocol)["imu"]
    note = "" if len(caps) == 1 else (f"{path}: the recorded reference is put on port {caps[0].port}'s clock "
                                      f"(of {', '.join(c.port for c in caps)}); give --port for another")
    return t0, channel.to_host, note


def recorded_reference(path: str | Path, markers=None, static_s: tuple[float, float] | None = None,
                       port: str | None = None, protocol: str | None = None):
    """The :class:`~imurig.rig.check.reference.Reference` of a recording's reference frames, its times on the IMU
    channel's device clock (s). Raises :class:`InputError` naming the file when it holds none, or a marker it does
    not stream."""
    from imurig.drivers.recording import read_recording
    from imurig.rig.check.markers import MarkerData
    from imurig.rig.check.reference import Reference, marker_reference

    path = Path(path)
    t0_ns, to_host, note = imu_clock_of(path, port, protocol)
    frames = recorded_frames(read_recording(path))
    if not frames:
        raise InputError(f"{path}: the recording holds no reference frames (/reference/frames); give --reference")
    log_ns = np.array([t for t, _ in frames], dtype=np.int64)
    t_s = _device_times((log_ns - t0_ns) * 1e-9, to_host)
    frames = [f for _, f in frames]
    marker_names = frames[-1].marker_names
    body_names = frames[-1].body_names
    notes = (note,) if note else ()
    if markers or (len(marker_names) >= 3):
        names = tuple(markers) if markers else marker_names
        positions = np.full((len(frames), len(names), 3), np.nan)
        for k, f in enumerate(frames):
            index = {n: i for i, n in enumerate(f.marker_names)}
            for j, n in enumerate(names):
                i = index.get(n)
                if i is not None:
                    positions[k, j] = f.marker_position_m[i]
        missing = [n for n in names if n not in marker_names]
        if missing:
            raise InputError(f"{path}: marker(s) {', '.join(missing)} not in the recorded reference; it has "
                             f"{', '.join(marker_names) or 'no labelled markers'}", param="markers")
        ref = marker_reference(MarkerData(t_s, names, positions, str(path)), path, static_s)
        return Reference(ref.kind, ref.path, ref.t_s, ref.q_lab_body, marker_residual_m=ref.marker_residual_m,
                         notes=ref.notes + notes)
    if len(body_names) != 1:
        raise InputError(f"{path}: the recorded reference has {len(body_names)} 6DOF bodies "
                         f"({', '.join(body_names) or 'none'}) and {len(marker_names)} labelled markers; give "
                         f"--markers, or check it with --rig (reference = \"NAME\")", param="markers")
    return Reference("orientation", path, t_s, body_orientation(frames, body_names[0]), notes=notes)


def body_orientation(frames, name: str) -> np.ndarray:
    """(N, 4) ``q_lab_body`` of the streamed body ``name`` in each frame (NaN where not seen or not streamed)."""
    out = np.full((len(frames), 4), np.nan)
    for k, f in enumerate(frames):
        if name in f.body_names:
            out[k] = f.q_lab_body[f.body_names.index(name)]
    ok = np.isfinite(out).all(axis=1)
    out[ok] = quat.normalize(out[ok])
    return out


def recorded_rig_references(rig, path: str | Path, static_s: tuple[float, float] | None = None):
    """Each rig body's reference from a recording's reference frames, as ``rig_check.rig_references`` gives them
    from a file: ``({body: Reference}, warnings)``. The rig file's ``markers = [...]`` name streamed labelled markers
    and ``reference = "NAME"`` a streamed 6DOF body (``drivers.reference.mapping.map_bodies``: an
    :class:`InputError` naming the body and listing what was streamed when one is not).

    A rig check of one recording scores its sensors on the recording's receive clock (``rig.imu_inputs``: each
    device clock mapped onto it, from the first raw read of any port), the clock the frames were received on: their
    times are their times on that clock (:func:`recorded_frames`) from that origin."""
    from imurig.drivers.recording import read_recording
    from imurig.drivers.reference.mapping import map_bodies
    from imurig.rig.check.markers import MarkerData
    from imurig.rig.check.reference import Reference, marker_reference

    path = Path(path)
    rec = read_recording(path)
    stored = recorded_frames(rec)
    if not stored:
        raise InputError(f"{path}: the recording holds no reference frames (/reference/frames); give --reference")
    firsts = [reads[0][0] for reads in rec.raw.values() if reads]
    if not firsts:
        raise InputError(f"{path}: recording has no raw byte channel (/raw/<port>)")
    t_s = (np.array([t for t, _ in stored], dtype=np.int64) - min(firsts)) * 1e-9
    frames = [f for _, f in stored]
    mapping = map_bodies(rig.bodies, frames[-1].body_names, frames[-1].marker_names, str(path))
    warnings: list[str] = []
    warnings += [f"body {b.name!r} (sensor {b.sensor}) has no reference in the rig file (markers = [...] or "
                 f"reference = \"NAME\"): not scored" for b in rig.bodies
                 if b.sensor is not None and b.name not in mapping]
    out = {}
    for body, m in mapping.items():
        if m.kind == "markers":
            positions = np.stack([m.markers_of(f) for f in frames])
            out[body] = marker_reference(MarkerData(t_s, m.names, positions, str(path)), path, static_s,
                                         label=f"body {body!r}")
            warnings += list(out[body].notes)
        else:
            out[body] = Reference("orientation", path, t_s, body_orientation(frames, m.names[0]))
    return out, warnings
