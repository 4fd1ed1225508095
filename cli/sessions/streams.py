"""What a session's rig stream is set up from: the stream's settings (``--estimator``, ``--bias``). Shared by
replay, live and record (the channels a replay drives are the library's:
:func:`imurig.rig.channels.recording_rig.sensor_channels`)."""
from __future__ import annotations


def stream_params(args, offline: bool):
    """The rig stream's settings from ``--estimator`` and ``--bias`` (:meth:`StreamParams.from_options`)."""
    from imurig.rig.stream import StreamParams

    return StreamParams.from_options(args.estimator, args.bias, offline=offline)


def say_heading(stream, say) -> None:
    """Tell once what holds each body's heading in ``stream`` (a :class:`imurig.rig.stream.RigStream`): the joint-
    held bodies, then each note of its heading stage (a rig with no joint to hold one, a joint that cannot)."""
    joints = stream.heading.plan.joints
    if joints:
        say("heading held by the joints: " + ", ".join(j.describe() for j in joints))
    for note in stream.heading.notes:
        say(note)


def estimator_words(name: str, replay) -> str:
    """What ``--estimator NAME`` runs on a replay's sensors: the name, and for ``auto`` what each resolves to
    (``auto: vqf`` when all take the same, else ``auto: vqf for imu0, gyro for imu1``)."""
    from imurig.rig.estimate.estimators import AUTO_ESTIMATOR, resolve_estimator

    if name != AUTO_ESTIMATOR:
        return name
    got = {s: resolve_estimator(name, ch.block.accel_m_s2 is not None) for s, ch in replay.channels.items()}
    if len(set(got.values())) == 1:
        return f"auto: {next(iter(got.values()))}"
    return "auto: " + ", ".join(f"{e} for {s}" for s, e in got.items())
