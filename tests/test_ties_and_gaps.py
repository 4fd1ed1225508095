"""Issue 24, item 1 and 9 loose ends, on the bundled recording (``replay_logs/broad07_xsens.mcap``):

- a sample whose time equals its neighbour's (a clock coarser than the rate, a resend) is kept by the offline path
  as by the live stream: one output row per input sample, a zero step that integrates nothing, the row at its
  neighbour's orientation (``imurig integrate`` made those rows NaN, the estimators dropped them);
- a live stream that drops an impossible gyro sample (1e300, NaN) marks the step over it as a gap and counts it with
  its time, as the batch report does (it was kept, counted as a sample, fed to the online bias; a NaN one vanished
  without a gap).
"""
from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from conftest import BUNDLED_LOG, run_cli
from imurig import quat
from imurig.drivers.capture import decode_capture, open_capture
from imurig.drivers.protocols import make_decoder
from imurig.drivers.sample import Sample, samples_to_block
from imurig.rig.estimate.bias import BiasSpec
from imurig.rig.estimate.estimators import ESTIMATORS, estimate
from imurig.rig.stream import SensorSetup, SensorStream, StreamParams, block_rate_hz, sensor_batch

ROWS = 15000          # 52.5 s of the recording: rest, then the fast rotation


@pytest.fixture(scope="module")
def samples():
    return decode_capture(open_capture(BUNDLED_LOG), make_decoder("xsens", sensor_id="imu"))[:ROWS]


@pytest.fixture(scope="module")
def csv_lines(tmp_path_factory):
    out = tmp_path_factory.mktemp("ties") / "s.csv"
    run_cli("decode", str(BUNDLED_LOG), "-o", str(out))
    return out.read_text().splitlines()[:ROWS + 1]


def _tied_rows(n: int) -> np.ndarray:
    return np.arange(5, n, 97)          # ~1 % of the rows, in the rest and in the fast rotation


def _tie(samples, rows):
    out = list(samples)
    for k in rows:
        out[k] = replace(out[k], t_s=out[k - 1].t_s)
    return out


def _load(path):
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def _angle_deg(a, b):
    return np.degrees(quat.angle_between_rad(a, b))


def test_integrate_keeps_every_row_of_a_log_with_repeated_times(tmp_path, csv_lines):
    """``imurig integrate`` of the recording with ~1 % of its times made equal to the previous one: every row is an
    orientation (was: those 155 rows NaN), each tied row is its neighbour's, and the other rows are exactly the
    integration of the log without the tied rows (a zero step integrates nothing)."""
    ties = _tied_rows(ROWS)
    lines = list(csv_lines)
    for k in ties:
        prev, row = lines[k].split(","), lines[k + 1].split(",")    # line 0 is the header
        lines[k + 1] = ",".join([prev[0], *row[1:]])
    bad, cut = tmp_path / "tied.csv", tmp_path / "cut.csv"
    bad.write_text("\n".join(lines) + "\n")
    skip = set((ties + 1).tolist())
    cut.write_text("\n".join(line for i, line in enumerate(csv_lines) if i not in skip) + "\n")
    proc = run_cli("integrate", str(bad), "-o", str(tmp_path / "tied_q.csv"))
    run_cli("integrate", str(cut), "-o", str(tmp_path / "cut_q.csv"))
    q_tied, q_cut = _load(tmp_path / "tied_q.csv")[:, 1:5], _load(tmp_path / "cut_q.csv")[:, 1:5]
    assert len(q_tied) == ROWS and np.isfinite(q_tied).all()
    np.testing.assert_array_equal(q_tied[ties], q_tied[ties - 1])
    assert _angle_deg(np.delete(q_tied, ties, axis=0), q_cut).max() < 1e-9
    assert f"{len(ties)} repeated times kept" in proc.stderr and "0 out-of-order" in proc.stderr
    assert f"{ROWS} orientations" in proc.stderr


@pytest.mark.parametrize("method", ["causal4", "centred4"])
def test_estimators_keep_repeated_times_and_the_stream_agrees(samples, method):
    """The gyro estimator's batch form keeps a tied row with its neighbour's orientation, and (causal4) the stream,
    fed a read at a time, gives the same rows and orientations to 1e-12."""
    ties = _tied_rows(len(samples))
    tied = _tie(samples, ties)
    block = samples_to_block(tied)
    q = estimate("gyro", block, method=method)
    assert np.isfinite(q).all()
    np.testing.assert_array_equal(q[ties], q[ties - 1])
    skip = set(ties.tolist())
    cut = estimate("gyro", samples_to_block([x for i, x in enumerate(tied) if i not in skip]), method=method)
    assert np.abs(np.delete(q, ties, axis=0) - cut).max() < 1e-12
    if method != "causal4":
        return
    params = StreamParams(method=method, bias=BiasSpec("none"))
    rate = block_rate_hz(block)
    s = SensorStream("imu", params, SensorSetup(rate_hz=rate))
    out = [s.push(tied[i:i + 37]) for i in range(0, len(tied), 37)]
    q_live = np.vstack([o.q_ref_sensor for o in out])
    rows, kept = sensor_batch(block, params, SensorSetup(rate_hz=rate))
    assert len(kept) == len(q_live) == len(tied) and s.dropped == 0
    assert np.abs(quat.canonical(q_live) - quat.canonical(rows.q_ref_sensor)).max() < 1e-12
    np.testing.assert_allclose(q_live, q, atol=1e-12)


def test_device_increments_at_a_repeated_time_compose_nothing_live_or_batch():
    """Xsens DeltaQ: a row at its neighbour's time (a resend) composes nothing, live as in the batch ``deltaq``."""
    from imurig.cli.bench.integrate import coning

    c = coning(10.0, 30.0, 1000.0, 2.0)
    t = c.t_s.copy()
    t[[300, 301, 1200]] = t[[299, 299, 1199]]
    tied = [Sample("imu", float(ti), gyro_rad_s=tuple(w), delta_q_wxyz=tuple(d))
            for ti, w, d in zip(t, c.gyro_rad_s, c.delta_q_wxyz)]
    batch = estimate("gyro", samples_to_block(tied), q0=c.q_true[0])
    assert np.isfinite(batch).all()
    np.testing.assert_array_equal(batch[[300, 301, 1200]], batch[[299, 299, 1199]])
    s = SensorStream("imu", StreamParams(bias=BiasSpec("none")), SensorSetup(q0=c.q_true[0], rate_hz=1000.0))
    live = np.vstack([s.push(tied[i:i + 23]).q_ref_sensor for i in range(0, len(tied), 23)])
    assert s.estimator.describe() == "gyro deltaq"
    assert np.abs(live - batch).max() < 1e-12


def _stream(samples, params, step=37):
    s = SensorStream("imu", params)
    out = [s.push(samples[i:i + step]) for i in range(0, len(samples), step)]
    return s, np.concatenate([o.t_s for o in out]), np.vstack([o.q_ref_sensor for o in out])


@pytest.mark.parametrize("value", [1e300, np.nan])
def test_stream_marks_an_invalid_sample_as_a_gap_and_reports_it(samples, value):
    """One gyro value of 1e300 (or NaN) in the recording, streamed a read at a time with the online bias: the sample
    is dropped, counted with its time, and the step over it is a gap; the later orientations stay within 1° of the
    undamaged stream; no numpy warning; the batch twin marks the same gap and agrees."""
    k = 9000                                                   # in the fast rotation
    bad = list(samples)
    bad[k] = replace(bad[k], gyro_rad_s=(value, 0.0, 0.0))
    params = StreamParams(method="causal4", bias=BiasSpec("auto"))
    _, t_good, q_good = _stream(samples, params)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s, t_bad, q_bad = _stream(bad, params)
    t_k = samples[k].t_s
    assert s.invalid == 1 and s.invalid_times_s == [t_k] and s.dropped == 1 and s.gaps == 1
    assert s.samples == len(samples) - 1 and t_k not in t_bad
    st = s.status()
    assert st.invalid == 1 and st.gaps == 1
    assert "1 invalid sample(s) dropped" in s.invalid_summary() and f"{t_k:.4f} s" in s.invalid_summary()
    after = t_good > t_k
    assert np.isfinite(q_bad).all()
    assert _angle_deg(q_good[after], q_bad[t_bad > t_k]).max() < 1.0
    # the batch twin (integrate --rig, export) marks the same gap: same orientations
    block = samples_to_block(bad)
    rows, kept = sensor_batch(block, replace(params, bias=BiasSpec("none")), SensorSetup(rate_hz=s.rate_hz))
    s2 = SensorStream("imu", replace(params, bias=BiasSpec("none")), SensorSetup(rate_hz=s.rate_hz))
    live = np.vstack([s2.push(bad[i:i + 37]).q_ref_sensor for i in range(0, len(bad), 37)])
    assert k not in kept and s2.gaps == 1
    assert np.abs(quat.canonical(live) - quat.canonical(rows.q_ref_sensor)).max() < 1e-12


@pytest.mark.skipif("vqf" not in ESTIMATORS, reason="vqf is not installed")
def test_a_filter_stream_never_sees_an_impossible_rate(samples):
    """The stream kept a 1e300 rate (finite) and handed it to VQF; now it is dropped before any estimator."""
    k = 9000
    bad = list(samples)
    bad[k] = replace(bad[k], gyro_rad_s=(1e300, 0.0, 0.0))
    params = StreamParams(estimator="vqf", bias=BiasSpec("none"))
    _, t_good, q_good = _stream(samples, params)
    s, t_bad, q_bad = _stream(bad, params)
    assert s.invalid == 1 and s.dropped == 1 and np.isfinite(q_bad).all()
    # a filter takes no times: one sample fewer misses that sample's turn (4.8° here, in the fast rotation) until
    # its gravity and heading corrections take it out; never a poisoned state
    late = t_good > samples[k].t_s + 5.0
    assert _angle_deg(q_good[late], q_bad[t_bad > samples[k].t_s + 5.0]).max() < 1.0
