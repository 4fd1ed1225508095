"""Building the real view on a replayed log, as ``imurig replay`` does (offscreen, paused clock)."""
from __future__ import annotations

from imurig.drivers.replay import ReplayClock
from imurig.drivers.sources import open_replay
from imurig.rig.estimate.bias import BiasSpec
from imurig.rig.model import default_rig, pointers_rig
from imurig.rig.stream import RigStream, SensorSetup, StreamParams, block_rate_hz

#: the view tests compare with the batch integrator: causal4, no bias, unless a test says otherwise
PARAMS = StreamParams(method="causal4", bias=BiasSpec("none"))


def replay_stream(log, rig=None, channels=None, params: StreamParams = PARAMS, setups=None):
    """(stream, replay) of ``log`` with its own sample rates, paused at 0."""
    if rig is not None and len(rig.sensors) == 1 and channels is None:
        channels = {rig.sensors[0]: None}
    replay = open_replay(log, channels, clock=ReplayClock(1.0, paused=True))
    sensors = list(replay.channels)
    if rig is None:
        rig = default_rig(sensors[0]) if len(sensors) == 1 else pointers_rig(sensors)
    setups = dict(setups or {})
    for s, ch in replay.channels.items():
        setups.setdefault(s, SensorSetup(rate_hz=block_rate_hz(ch.block, params.estimator)))
    stream = RigStream(rig, replay.sources, params, setups, to_host=replay.to_host, replay=replay)
    return stream, replay


def replay_view(plotter, log, rig=None, channels=None, params: StreamParams = PARAMS, setups=None, **options):
    """A :class:`RibbonView` drawing the stream of ``log``; returns (view, stream)."""
    from imurig.viz.view import RibbonView, ViewOptions

    stream, _ = replay_stream(log, rig, channels, params, setups)
    view = RibbonView(plotter, stream.rig, ViewOptions(**options), frames=stream.step, playback=stream)
    return view, stream
