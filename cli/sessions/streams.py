"""What a session's rig stream is set up from: the stream's settings (``--estimator``, ``--bias``). Shared by
replay, live and record (the channels a replay drives are the library's:
:func:`imurig.rig.channels.recording_rig.sensor_channels`)."""
from __future__ import annotations


def stream_params(args, offline: bool):
    """The rig stream's settings from ``--estimator`` and ``--bias`` (:meth:`StreamParams.from_options`)."""
    from imurig.rig.stream import StreamParams

    return StreamParams.from_options(args.estimator, args.bias, offline=offline)
