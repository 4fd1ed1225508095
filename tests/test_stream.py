"""The rig stream: every estimator's streaming form equals its batch form in any split, the online bias equals its
batch twin, and several sensors are posed at matching times; on the bundled logs and BROAD trials."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import BROAD, BUNDLED_LOG, ROOT
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.drivers.capture import decode_capture, open_capture
from imurig.drivers.protocols import make_decoder
from imurig.drivers.replay import ReplayClock
from imurig.drivers.sample import Sample, SampleBlock, samples_to_block
from imurig.drivers.sources import open_replay
from imurig.errors import InputError
from imurig.rig.estimate.bias import BiasSpec, OnlineBias, estimate_bias, online_bias
from imurig.rig.estimate.estimators import ESTIMATORS, estimate
from imurig.rig.estimate.integrate import integrate
from imurig.rig.model import default_rig, load_rig
from imurig.rig.stream import (
    MAX_LAG_S,
    RigStream,
    SensorSetup,
    SensorStream,
    StreamParams,
    block_rate_hz,
    pose_batch,
    sensor_batch,
    warmup_rate_hz,
)

TRIAL07 = BROAD / "07_undisturbed_fast_rotation_B.hdf5"
ARM_PAIR = ROOT / "replay_logs" / "arm_pair_xsens.mcap"
ARM_RIG = ROOT / "replay_logs" / "arm_pair.toml"


@pytest.fixture(scope="module")
def log_samples():
    cap = open_capture(BUNDLED_LOG)
    return decode_capture(cap, make_decoder("xsens", sensor_id="imu"))


def _splits(n: int, seed: int) -> list[tuple[int, int]]:
    """Read-sized pieces of 0..n: single samples, a few, hundreds."""
    rng = np.random.default_rng(seed)
    edges = np.unique(np.r_[0, 1, 2, 17, np.sort(rng.integers(3, n, 300)), n])
    return list(zip(edges[:-1], edges[1:]))


def _stream_all(stream: SensorStream, samples, seed=0):
    out = [stream.push(samples[a:b]) for a, b in _splits(len(samples), seed)]
    t = np.concatenate([o.t_s for o in out])
    return t, np.vstack([o.q_ref_sensor for o in out]), np.concatenate([o.speed_rad_s for o in out])


@pytest.mark.parametrize("name", ["gyro", "vqf", "fusion"])
@pytest.mark.parametrize("bias", ["none", "fixed", "auto"])
def test_streaming_form_equals_batch_in_any_split(log_samples, name, bias):
    """Live and replay feed a read at a time; the batch runs the whole block: same orientations (1e-12), for every
    estimator and every bias a stream takes, on 40 s of the bundled log (rest, then fast rotation)."""
    if name not in ESTIMATORS:
        pytest.skip(f"{name} is not installed")
    samples = log_samples[:11500]
    spec = {"none": BiasSpec("none"), "fixed": BiasSpec("fixed", (0.004, 0.002, -0.004)), "auto": BiasSpec("auto")}
    params = StreamParams(estimator=name, method="causal4" if name == "gyro" else None, bias=spec[bias])
    block = samples_to_block(samples)
    rate = block_rate_hz(block, name)
    t, q, speed = _stream_all(SensorStream("imu", params, SensorSetup(rate_hz=rate)), samples, seed=len(bias))
    rows, kept = sensor_batch(block, params, SensorSetup(rate_hz=rate))
    np.testing.assert_array_equal(t, rows.t_s)
    assert np.abs(quat.canonical(q) - quat.canonical(rows.q_ref_sensor)).max() < 1e-12
    np.testing.assert_allclose(speed, rows.speed_rad_s, atol=1e-15)
    if name == "gyro" and bias != "auto":     # and the batch form is the integrator itself
        b = np.zeros(3) if bias == "none" else np.array(spec[bias].value_rad_s)
        ref, _ = integrate(block.t_s, block.gyro_rad_s, method="causal4", bias_rad_s=b, nominal_dt_s=1 / rate)
        np.testing.assert_allclose(q, ref, atol=1e-12)


def test_a_stream_learns_the_rate_from_its_first_steps(log_samples):
    """Without a given rate the first samples wait until the rate is known, then come out: the same as a batch run
    at that rate."""
    samples = log_samples[:3000]
    s = SensorStream("imu", StreamParams(method="causal4", bias=BiasSpec("none")))
    first = s.push(samples[:5])
    assert len(first) == 0 and s.estimator is None
    rest = s.push(samples[5:])
    assert len(rest) == 3000 and abs(s.rate_hz - 1 / 0.0035) < 1e-6
    block = samples_to_block(samples)
    assert s.rate_hz == warmup_rate_hz(block.t_s)
    rows, _ = sensor_batch(block, s.params, SensorSetup(rate_hz=s.rate_hz))
    np.testing.assert_allclose(rest.q_ref_sensor, rows.q_ref_sensor, atol=1e-12)


def test_device_increments_compose_live_as_in_the_batch():
    """Xsens DeltaQ: the gyro estimator composes the device's increments live, the batch ``deltaq`` method."""
    from imurig.cli.bench.integrate import coning

    c = coning(10.0, 30.0, 1000.0, 5.0)
    samples = [Sample("imu", float(t), gyro_rad_s=tuple(w), delta_q_wxyz=tuple(d))
               for t, w, d in zip(c.t_s, c.gyro_rad_s, c.delta_q_wxyz)]
    s = SensorStream("imu", StreamParams(bias=BiasSpec("none")), SensorSetup(q0=c.q_true[0], rate_hz=1000.0))
    t, q, _ = _stream_all(s, samples)
    assert s.estimator.describe() == "gyro deltaq"
    assert np.degrees(quat.angle_between_rad(q, c.q_true)).max() < 1e-9
    batch = estimate("gyro", samples_to_block(samples), q0=c.q_true[0])
    assert np.abs(q - batch).max() < 1e-12


def test_late_samples_are_dropped_and_counter_jumps_held():
    times = [0.0, 0.01, 0.02, 0.015, 0.03, 0.04, 0.10, 0.11]
    s = SensorStream("imu", StreamParams(method="zoh", bias=BiasSpec("none")), SensorSetup(rate_hz=100.0))
    rows = s.push([Sample("imu", t, gyro_rad_s=(0.0, 0.0, 1.0)) for t in times])
    assert rows.t_s.tolist() == [0.0, 0.01, 0.02, 0.03, 0.04, 0.10, 0.11]
    assert s.dropped == 1
    np.testing.assert_allclose(rows.q_ref_sensor[-1], [np.cos(0.055), 0, 0, np.sin(0.055)], atol=1e-12)
    # a flag on a dropped sample moves to the next kept one, as in the batch integrator
    flagged = [Sample("imu", 0.12, gyro_rad_s=(0.0, 0.0, 1.0)), Sample("imu", 0.115, gyro_rad_s=(0, 0, 1.0), flags=1),
               Sample("imu", 0.13, gyro_rad_s=(0.0, 0.0, 1.0))]
    rows = s.push(flagged)
    assert rows.t_s.tolist() == [0.12, 0.13] and s.gaps == 1 and s.dropped == 2
    # a time equal to the newest kept one is no late sample: kept (a coarse device clock gives ties)
    rows = s.push([Sample("imu", 0.13, gyro_rad_s=(0.0, 0.0, 1.0)), Sample("imu", 0.14, gyro_rad_s=(0, 0, 1.0))])
    assert rows.t_s.tolist() == [0.13, 0.14] and s.dropped == 2 and np.isfinite(rows.q_ref_sensor).all()


def test_online_bias_streams_as_its_batch_twin_and_finds_the_rest_bias():
    """BROAD trials start at rest: the online bias finds within its first second what the offline first-rest
    estimate finds over the whole rest, and holds it while the sensor moves."""
    block = read_broad(TRIAL07).block
    series, tracker = online_bias(block.t_s, block.gyro_rad_s)
    live = OnlineBias()
    parts = [live.update(block.t_s[a:b], block.gyro_rad_s[a:b]) for a, b in _splits(len(block), 5)]
    np.testing.assert_allclose(np.vstack(parts), series, atol=1e-15)
    offline = estimate_bias(block.t_s, block.gyro_rad_s)           # the first rest: 0 to 26.9 s
    first = np.array(tracker.changes[0].bias_rad_s)
    # one second of rest gives the bias to within the noise of its mean (~2e-4 rad/s an axis; the bias is ~6e-3) …
    assert tracker.changes[0].t_s == pytest.approx(1.0, abs=0.01)
    assert np.linalg.norm(first - offline.bias_rad_s) < 6e-4
    # … and by the end of the rest, the mean over its whole windows: the offline estimate over almost the same rows
    after_rest = series[np.searchsorted(block.t_s, 27.5)]
    assert np.linalg.norm(after_rest - offline.bias_rad_s) < 1.5e-4
    assert np.all(series[: int(285.7)] == 0.0)                      # causal: nothing before the first window closed
    moving = np.linalg.norm(block.gyro_rad_s, axis=1) > 1.0
    assert tracker.found and np.all(series[moving].std(axis=0) < 1e-3)


def test_stream_takes_only_causal_bias():
    with pytest.raises(InputError, match="looks ahead"):
        SensorStream("imu", StreamParams(bias=BiasSpec("rest")))
    assert BiasSpec.parse("auto", offline=False).kind == "auto"
    assert BiasSpec.parse("auto", offline=True).kind == "rest"
    assert BiasSpec.parse("online", offline=True).kind == "auto"
    with pytest.raises(InputError, match="bias takes none, auto"):
        BiasSpec.parse("0.1,0.2", offline=False)


@pytest.mark.parametrize("name", ["gyro", "vqf"])
def test_replay_of_a_log_equals_the_batch_pipeline(name):
    """The bundled log replayed frame by frame through the stream (as ``imurig replay`` does) gives every
    orientation of the batch pipeline on the same decoded samples, sample for sample."""
    if name not in ESTIMATORS:
        pytest.skip(f"{name} is not installed")
    replay = open_replay(BUNDLED_LOG, clock=ReplayClock(1.0, paused=True))
    (sensor, channel), = replay.channels.items()
    # (the gyro's batch default is centred4, one sample of look-ahead: a replay runs the causal method)
    params = StreamParams(estimator=name, method="causal4" if name == "gyro" else None)
    setup = SensorSetup(rate_hz=block_rate_hz(channel.block, name))
    rig = default_rig(sensor)
    stream = RigStream(rig, replay.sources, params, {sensor: setup}, replay=replay)
    frames = []
    for k in range(1, 61):
        replay.clock.seek(k * 1.0)
        frames.append(stream.step())
    q = np.vstack([f.q_ref_sensor[sensor] for f in frames])
    batch = pose_batch(rig, {sensor: channel.block}, params, {sensor: setup})
    assert len(q) > 60 * 280
    assert np.abs(quat.canonical(q) - quat.canonical(batch.q_ref_sensor[sensor][:len(q)])).max() < 1e-9
    # the pointer's tip is the body x axis, 1 m out
    tips = np.vstack([f.points_m["tip"] for f in frames])
    np.testing.assert_allclose(tips, quat.rotate(q, [1.0, 0.0, 0.0]), atol=1e-12)
    st = frames[-1].status[0]
    assert st.samples == len(q) and st.source.checksum_errors == 0 and st.estimator.startswith(name)
    # a seek starts over: the next frame says so and brings the history up to the new position
    stream.seek(5.0)
    again = stream.step()
    assert again.restart and len(again) == pytest.approx(5.0 * 285.7, abs=300)
    np.testing.assert_allclose(again.q_ref_sensor[sensor], q[:len(again)], atol=1e-12)


def test_bundled_arm_pair_is_posed_at_the_same_moment():
    """The bundled two-port log (BROAD trials 02 and 07 as two IMUs, device clocks 370 s apart, latency timers
    5.3 ms out of phase): at each upper-arm sample the forearm is posed from its own IMU at that moment (sample i of
    both trials was taken at the same time), and the stream equals the batch posing."""
    rig = load_rig(ARM_RIG)
    replay = open_replay(ARM_PAIR, {"ttyUSB0": "ttyUSB0", "ttyUSB1": "ttyUSB1"}, clock=ReplayClock(1.0, paused=True))
    params = StreamParams(method="causal4", bias=BiasSpec("none"))
    setups = {s: SensorSetup(rate_hz=block_rate_hz(ch.block)) for s, ch in replay.channels.items()}
    stream = RigStream(rig, replay.sources, params, setups, to_host=replay.to_host, replay=replay)
    frames = []
    for k in range(1, 121):
        replay.clock.seek(k * 0.25)
        frames.append(stream.step())
    upper = np.vstack([f.q_ref_body["upper_arm"] for f in frames])
    fore = np.vstack([f.q_ref_body["forearm"] for f in frames])
    n = len(upper)
    assert n > 0.95 * 30 * 285.7
    own = {s: integrate(ch.block.t_s, ch.block.gyro_rad_s, method="causal4")[0] for s, ch in replay.channels.items()}
    assert np.degrees(quat.angle_between_rad(upper, own["ttyUSB0"][:n])).max() < 1e-6
    err_deg = np.degrees(quat.angle_between_rad(fore, own["ttyUSB1"][:n]))
    assert np.median(err_deg) < 0.5 and np.percentile(err_deg, 99) < 2.0
    assert np.degrees(quat.angle_between_rad(upper, fore)).max() > 30.0   # the elbow really bends
    assert frames[-1].held_poses == 0
    # the wrist is the elbow plus the forearm's lever, in the world
    elbow = np.vstack([f.points_m["elbow"] for f in frames])
    wrist = np.vstack([f.points_m["wrist"] for f in frames])
    np.testing.assert_allclose(wrist - elbow, quat.rotate(fore, [0.25, 0.0, 0.0]), atol=1e-12)
    batch = pose_batch(rig, {s: ch.block for s, ch in replay.channels.items()}, params, setups, replay.to_host)
    np.testing.assert_allclose(wrist, batch.points_m["wrist"][:n], atol=1e-9)


def test_a_silent_sensor_is_held_after_the_lag_and_counted():
    """Only the lead's port has data: after MAX_LAG_S the rig is posed with the other sensor held (counted)."""
    rig = load_rig(ARM_RIG)
    replay = open_replay(ARM_PAIR, {"ttyUSB0": "ttyUSB0"}, clock=ReplayClock(1.0, paused=True))

    class Silent:
        status = None

        def drain(self):
            return []

    sources = {"ttyUSB0": replay.sources["ttyUSB0"], "ttyUSB1": Silent()}
    to_host = {"ttyUSB0": replay.to_host["ttyUSB0"], "ttyUSB1": lambda t: t}
    stream = RigStream(rig, sources, StreamParams(bias=BiasSpec("none")), to_host=to_host, replay=replay)
    posed = 0
    for k in range(1, 11):
        replay.clock.seek(k * 0.5)
        f = stream.step()
        posed += len(f)
        if len(f):
            assert np.allclose(f.q_ref_sensor["ttyUSB1"], quat.IDENTITY)
    assert posed > (5.0 - MAX_LAG_S - 0.6) * 285.7
    assert stream.held_poses == posed


class _Interrupted:
    """A replay source whose samples stop at ``stop_s`` of its device time (from its first sample) and come back
    at ``back_s`` (never, by default): a sensor unplugged, and plugged in again."""

    def __init__(self, source, stop_s: float, back_s: float = np.inf) -> None:
        self.source, self.stop_s, self.back_s = source, stop_s, back_s
        self.status = source.status
        self.t0 = None
        self.last_kept_t_s = None        # device time of the last sample passed on before the stop

    def drain(self):
        out = []
        for sample in self.source.drain():
            self.t0 = sample.t_s if self.t0 is None else self.t0
            if not self.stop_s <= sample.t_s - self.t0 < self.back_s:
                out.append(sample)
                if sample.t_s - self.t0 < self.stop_s:
                    self.last_kept_t_s = sample.t_s
        return out


def _arm_pair_stream(stop_s: float, back_s: float = np.inf):
    rig = load_rig(ARM_RIG)
    replay = open_replay(ARM_PAIR, {"ttyUSB0": "ttyUSB0", "ttyUSB1": "ttyUSB1"}, clock=ReplayClock(1.0, paused=True))
    lead = _Interrupted(replay.sources["ttyUSB0"], stop_s, back_s)
    sources = {"ttyUSB0": lead, "ttyUSB1": replay.sources["ttyUSB1"]}
    params = StreamParams(method="causal4", bias=BiasSpec("none"))
    setups = {s: SensorSetup(rate_hz=block_rate_hz(ch.block)) for s, ch in replay.channels.items()}
    stream = RigStream(rig, sources, params, setups, to_host=replay.to_host, replay=replay)
    own = {s: integrate(ch.block.t_s, ch.block.gyro_rad_s, method="causal4")[0] for s, ch in replay.channels.items()}
    return replay, lead, stream, own


def test_a_lost_lead_hands_the_posing_to_the_other_sensor():
    """The upper arm's IMU (the lead) goes silent 3 s in: after MAX_LAG_S the forearm's IMU leads, the poses go on
    at its sample times (the old code made none after the cut), the upper arm held at its last orientation and
    counted, and the HUD says whose times the rig is posed at."""
    replay, lead, stream, own = _arm_pair_stream(stop_s=3.0)
    frames = []
    for k in range(1, 41):
        replay.clock.seek(k * 0.25)
        frames.append(stream.step())
    t = np.concatenate([f.t_s for f in frames])
    upper = np.vstack([f.q_ref_sensor["ttyUSB0"] for f in frames])
    fore = np.vstack([f.q_ref_sensor["ttyUSB1"] for f in frames])
    assert np.all(np.diff(t) > 0)                                  # one time line, never back across the hand-over
    t_cut = float(replay.to_host["ttyUSB0"](np.array([lead.last_kept_t_s]))[0])
    assert len(stream.lead_changes) == 1
    t_change, new_lead = stream.lead_changes[0]
    assert new_lead == "ttyUSB1" and frames[-1].lead == "ttyUSB1" and frames[0].lead == "ttyUSB0"
    assert abs(t_change - t_cut) < 0.01                            # poses go on from the upper arm's last one
    after = t > t_cut
    assert after.sum() > (10.0 - 3.0 - MAX_LAG_S - 0.6) * 285.7
    # the forearm leads: its own orientations, sample after sample, from where it takes over
    i0 = int(np.argmin(quat.angle_between_rad(own["ttyUSB1"], fore[after][0])))
    run = own["ttyUSB1"][i0:i0 + int(after.sum())]
    assert np.degrees(quat.angle_between_rad(fore[after], run)).max() < 1e-6
    # the upper arm is held at its last sample's orientation, and every such pose is counted
    i_last = int(np.searchsorted(replay.channels["ttyUSB0"].block.t_s, lead.last_kept_t_s))
    assert np.degrees(quat.angle_between_rad(upper[after], own["ttyUSB0"][i_last])).max() < 1e-6
    assert frames[-1].held_poses == int(after.sum())
    assert np.degrees(quat.angle_between_rad(fore[after][:1], fore[after][-1:])).max() > 1.0   # and it moves on


def test_a_lost_lead_that_comes_back_is_posed_again_not_held():
    """The lead is silent from 3 s to 5 s: once back it is slerped to the new lead's times like any other sensor,
    no longer held, and the lead stays with the forearm (no hand-over back and forth)."""
    replay, lead, stream, own = _arm_pair_stream(stop_s=3.0, back_s=5.0)
    held_at = {}
    frames = []
    for k in range(1, 41):
        replay.clock.seek(k * 0.25)
        frames.append(stream.step())
        held_at[k * 0.25] = stream.held_poses
    assert [s for _, s in stream.lead_changes] == ["ttyUSB1"]
    assert held_at[10.0] == held_at[5.5] > 0.5 * 285.7             # held while it was silent only
    # through its silence it keeps what it last said, also for the poses made after it came back (the slerp
    # across the silence would have turned it from its last orientation to its first new one)
    t_all = np.concatenate([f.t_s for f in frames])
    up_all = np.vstack([f.q_ref_sensor["ttyUSB0"] for f in frames])
    host_all = replay.to_host["ttyUSB0"](replay.channels["ttyUSB0"].block.t_s)
    i_last = int(np.searchsorted(replay.channels["ttyUSB0"].block.t_s, lead.last_kept_t_s))
    i_back = int(np.searchsorted(replay.channels["ttyUSB0"].block.t_s - lead.t0, 5.0))
    silent = (t_all > host_all[i_last]) & (t_all < host_all[i_back])
    assert np.degrees(quat.angle_between_rad(up_all[silent], up_all[silent][0])).max() < 1e-9
    assert held_at[10.0] == int(silent.sum())
    # from 5.5 s on it turns as its own samples do (a gyro integration's turn is the same across its gap):
    # ~1.5° of turn (held, it would be off by all of it), matched to a few thousandths of a degree
    t = np.concatenate([f.t_s for f in frames])
    upper = np.vstack([f.q_ref_sensor["ttyUSB0"] for f in frames])
    host = replay.to_host["ttyUSB0"](replay.channels["ttyUSB0"].block.t_s)
    back = t > host[0] + 5.5
    mine = own["ttyUSB0"][np.searchsorted(host, t[back])]
    turn_stream = quat.multiply(quat.conjugate(upper[back][:1]), upper[back])
    turn_own = quat.multiply(quat.conjugate(mine[:1]), mine)
    assert np.degrees(quat.angle_between_rad(turn_own[:1], turn_own)).max() > 1.0
    assert np.degrees(quat.angle_between_rad(turn_stream, turn_own)).max() < 0.05


def test_filters_need_the_accelerometer_in_a_stream():
    if "vqf" not in ESTIMATORS:
        pytest.skip("vqf is not installed")
    s = SensorStream("imu", StreamParams(estimator="vqf"), SensorSetup(rate_hz=100.0))
    with pytest.raises(InputError, match="accelerometer"):
        s.push([Sample("imu", 0.0, gyro_rad_s=(0.0, 0.0, 0.0))])
    with pytest.raises(InputError, match="accelerometer"):
        sensor_batch(SampleBlock(t_s=np.arange(3.0), gyro_rad_s=np.zeros((3, 3))), StreamParams(estimator="vqf"))


@pytest.mark.parametrize("estimator", ["vqf", "fusion"])
def test_replay_command_stream_equals_integrate_command(cli, tmp_path, estimator):
    """``imurig replay LOG --estimator E`` runs the stream that ``imurig integrate LOG --estimator E`` runs in one
    batch: on the bundled BROAD log, the replayed orientations equal the command's CSV sample for sample (1e-9),
    with the online bias in both. And the replay draws its screenshot."""
    import argparse

    from imurig.cli.sessions.replay import replay_stream

    if estimator not in ESTIMATORS:
        pytest.skip(f"{estimator} is not installed")
    out = tmp_path / "q.csv"
    cli("integrate", str(BUNDLED_LOG), "--estimator", estimator, "--bias", "online", "-o", str(out))
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    args = argparse.Namespace(log=str(BUNDLED_LOG), port=None, rig=None, protocol=None, estimator=estimator,
                              bias="auto", reference=None)
    stream = replay_stream(args, ReplayClock(1.0, paused=True))
    q = []
    for k in range(1, 31):
        stream.clock.seek(k * 2.0)
        q.append(next(iter(stream.step().q_ref_sensor.values())))
    q = np.vstack(q)
    assert len(q) > 60 * 280
    assert np.abs(quat.canonical(q) - quat.canonical(table[:len(q), 1:])).max() < 1e-9
    png = tmp_path / f"{estimator}.png"
    proc = cli("replay", str(BUNDLED_LOG), "--estimator", estimator, "--screenshot", str(png), "--size", "320x240")
    assert f"estimator {estimator}, bias auto" in proc.stderr and png.stat().st_size > 10_000


@pytest.mark.parametrize("rate_hz", [100.0, None])
def test_a_reconnect_that_restarts_the_device_clock_starts_a_new_segment(rate_hz):
    """After a reconnect the device clock may start again from 0 (first sample flagged FLAG_GAP_BEFORE): those
    samples are kept as a new segment, not dropped until the new clock passes the old maximum, and the orientation is
    held across the restart (never integrated across)."""
    from imurig.drivers.sample import FLAG_GAP_BEFORE

    def batch(t0, flag_first=False):
        return [Sample("imu", t0 + 0.01 * i, gyro_rad_s=(0.0, 0.0, 0.1),
                       flags=FLAG_GAP_BEFORE if (flag_first and i == 0) else 0) for i in range(500)]

    s = SensorStream("imu", StreamParams(method="zoh", bias=BiasSpec("none")), SensorSetup(rate_hz=rate_hz))
    first = s.push(batch(100.0))
    second = s.push(batch(0.0, flag_first=True))
    assert len(first) + len(second) >= 1000 - 21 and len(second) == 500     # only a rate warm-up waits
    assert s.dropped == 0 and s.gaps == 1
    np.testing.assert_allclose(second.t_s, 0.01 * np.arange(500), atol=1e-12)
    # held across the restart, then 499 steps of 0.01 s at 0.1 rad/s about z
    angle = lambda q: 2 * np.arctan2(q[3], q[0])                                    # noqa: E731
    np.testing.assert_allclose(angle(second.q_ref_sensor[0]), angle(first.q_ref_sensor[-1]), atol=1e-12)
    np.testing.assert_allclose(angle(second.q_ref_sensor[-1]) - angle(second.q_ref_sensor[0]), 0.499, atol=1e-9)
    # an unflagged step back is still a late sample, dropped
    s.push([Sample("imu", 1.0, gyro_rad_s=(0.0, 0.0, 1.0))])
    assert s.dropped == 1


def test_each_sensor_status_holds_its_sources_health_as_the_source_returned_it():
    """A replayed log's source reports a SourceStatus, and the stream's SensorStatus holds it whole (what the old
    field-by-field copy dropped, such as the reads, comes through); a source without a status reports none."""
    from imurig.drivers.source_status import NO_SOURCE_STATUS, SourceStatus

    replay = open_replay(BUNDLED_LOG, clock=ReplayClock(1.0, paused=True))
    (sensor, channel), = replay.channels.items()
    stream = RigStream(default_rig(sensor), replay.sources, StreamParams(method="causal4"), replay=replay)
    replay.clock.seek(5.0)
    st = stream.step().status[0]
    src = replay.sources[sensor].status
    assert isinstance(src, SourceStatus) and st.source == src
    assert src.port == channel.capture.port and src.reads == replay.sources[sensor].chunks_fed > 0
    assert 0 < src.bytes_in < sum(len(c) for _, c in channel.capture.chunks) and src.samples >= st.samples > 0
    assert f"{src.samples} samples" in src.summary()

    assert SensorStream(sensor).status(None).source is NO_SOURCE_STATUS     # a stand-in with no health of its own


def test_a_stream_imports_its_estimators_package_when_made_not_in_its_first_steps():
    """VQF (the live default ``auto``) is imported by the stream's constructor, so that the step that starts the
    first sensor's estimator (a live frame) does not wait ~50 ms for the import; the stream's results are the same."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from imurig.rig.model import default_rig\n"
            "from imurig.rig.stream import RigStream, StreamParams\n"
            "class Silent:\n"
            "    status = None\n"
            "    def drain(self):\n"
            "        return []\n"
            "before = 'vqf' in sys.modules\n"
            "RigStream(default_rig('s'), {'s': Silent()}, StreamParams(estimator='auto'))\n"
            "print(before, 'vqf' in sys.modules)\n")
    pytest.importorskip("vqf")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True"]
