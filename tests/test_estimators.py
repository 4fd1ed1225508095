"""The estimator registry: names, NaN rows for dropped samples, streaming forms equal to the batch forms."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import BROAD
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.drivers.sample import FLAG_GAP_BEFORE, SampleBlock
from imurig.errors import InputError
from imurig.rig.estimate import estimators as E
from imurig.rig.estimate.integrate import integrate


@pytest.fixture(scope="module")
def block():
    """Four seconds of real motion from BROAD trial 07 (rows 8000–9142)."""
    b = read_broad(BROAD / "07_undisturbed_fast_rotation_B.hdf5").block
    rows = slice(8000, 9143)
    return SampleBlock(t_s=b.t_s[rows] - b.t_s[8000], gyro_rad_s=b.gyro_rad_s[rows],
                       accel_m_s2=b.accel_m_s2[rows], mag=b.mag[rows], mag_unit="uT")


def test_available_names():
    assert E.ESTIMATORS[0] == "gyro"
    assert set(E.ESTIMATORS) <= set(E.ALL_ESTIMATORS) == {"gyro", "vqf", "fusion"}
    with pytest.raises(InputError, match="expected one of gyro, vqf, fusion"):
        E.estimate("kalman", SampleBlock(t_s=np.zeros(1), gyro_rad_s=np.zeros((1, 3))))


def test_a_new_estimator_class_registers_itself():
    class Still(E.Estimator):
        name = "still-test"

        def update(self, t_s, gyro_rad_s, *rest):
            return np.tile(self.q0, (len(t_s), 1))

    try:
        assert E.estimator_class("still-test") is Still
        q = E.estimate("still-test", SampleBlock(t_s=np.arange(4.0), gyro_rad_s=np.ones((4, 3))), q0=[0, 1, 0, 0])
        np.testing.assert_array_equal(q, np.tile([0, 1.0, 0, 0], (4, 1)))
    finally:
        del E.ESTIMATOR_CLASSES["still-test"]


def test_gyro_estimate_is_the_integrator_with_nan_rows_for_dropped_samples(block):
    t = block.t_s.copy()
    t[100] = t[98]                                   # a late time: dropped
    t[200] = t[199]                                  # a repeated time: kept, a zero step
    b = SampleBlock(t_s=t, gyro_rad_s=block.gyro_rad_s)
    q = E.estimate("gyro", b, q0=quat.from_rotvec([0.3, 0, 0]))
    assert q.shape == (len(b), 4) and np.isnan(q[100]).all() and np.isfinite(np.delete(q, 100, 0)).all()
    np.testing.assert_array_equal(q[200], q[199])
    ref, report = integrate(t, block.gyro_rad_s, q0=quat.from_rotvec([0.3, 0, 0]))
    np.testing.assert_array_equal(q[report.kept_indices], ref)


def test_gyro_estimate_honours_counter_jump_flags(block):
    flags = np.zeros(len(block), dtype=np.int64)
    flags[500] = FLAG_GAP_BEFORE
    b = SampleBlock(t_s=block.t_s, gyro_rad_s=block.gyro_rad_s, flags=flags)
    q = E.estimate("gyro", b)
    held = quat.multiply(q[499], quat.from_rotvec(block.gyro_rad_s[499] * (block.t_s[500] - block.t_s[499])))
    assert quat.angle_between_rad(q[500], held) < 1e-12
    assert quat.angle_between_rad(E.estimate("gyro", block)[500], held) > 1e-7


def test_gyro_streaming_equals_batch_causal(block):
    rate_hz = 1.0 / np.median(np.diff(block.t_s))
    batch = E.estimate("gyro", block, method="causal4")
    batch_nominal, _ = integrate(block.t_s, block.gyro_rad_s, method="causal4", nominal_dt_s=1 / rate_hz)
    np.testing.assert_allclose(batch, batch_nominal, atol=1e-15)
    s = E.new_estimator("gyro", rate_hz, method="causal4")
    live = np.vstack([s.update(block.t_s[i:i + 1], block.gyro_rad_s[i:i + 1]) for i in range(len(block))])
    np.testing.assert_allclose(live, batch, atol=1e-12)


@pytest.mark.parametrize("name", ["vqf", "fusion"])
def test_filter_streaming_equals_batch(block, name):
    if name not in E.ESTIMATORS:
        pytest.skip(f"{name} not installed")
    rate_hz = 1.0 / np.median(np.diff(block.t_s))
    batch = E.estimate(name, block)
    s = E.new_estimator(name, rate_hz)
    rows = [slice(i, i + 1) for i in range(len(block))]
    live = np.vstack([s.update(block.t_s[r], block.gyro_rad_s[r], block.accel_m_s2[r], block.mag[r]) for r in rows])
    np.testing.assert_allclose(quat.canonical(live), quat.canonical(batch), atol=1e-12)
    # without a magnetometer the filters still give an upright orientation (6D)
    no_mag = SampleBlock(t_s=block.t_s, gyro_rad_s=block.gyro_rad_s, accel_m_s2=block.accel_m_s2)
    q6 = E.estimate(name, no_mag)
    z_body_in_earth = quat.rotate(q6[-1], quat.rotate(quat.conjugate(batch[-1]), [0, 0, 1.0]))
    assert z_body_in_earth[2] > 0.99   # inclination agrees with the 9D estimate


@pytest.mark.parametrize("name", ["vqf", "fusion"])
def test_filters_need_the_accelerometer(block, name):
    if name not in E.ESTIMATORS:
        pytest.skip(f"{name} not installed")
    with pytest.raises(InputError, match="accelerometer"):
        E.estimate(name, SampleBlock(t_s=block.t_s, gyro_rad_s=block.gyro_rad_s))
    with pytest.raises(InputError, match="sample rate must be > 0"):
        E.new_estimator(name, 0.0)


def test_gyro_estimator_uses_device_increments_when_every_row_has_one():
    from imurig.cli.bench.integrate import coning

    c = coning(10.0, 30.0, 1000.0, 5.0)
    dq = c.delta_q_wxyz.copy()
    dq[0] = np.nan                                     # the first packet's increment predates the recording
    b = SampleBlock(t_s=c.t_s, gyro_rad_s=c.gyro_rad_s, delta_q_wxyz=dq)
    q = E.estimate("gyro", b, q0=c.q_true[0])
    assert np.degrees(quat.angle_between_rad(q, c.q_true)).max() < 1e-9
    rates_only = E.estimate("gyro", b, q0=c.q_true[0], method="centred4")
    assert np.degrees(quat.angle_between_rad(rates_only, c.q_true)).max() > 1e-6


def _coning_block(first_dq_nan: bool = True):
    from imurig.cli.bench.integrate import coning

    c = coning(10.0, 30.0, 1000.0, 2.0)
    dq = c.delta_q_wxyz.copy()
    if first_dq_nan:
        dq[0] = np.nan                                 # the first packet's increment predates the recording
    return c, SampleBlock(t_s=c.t_s, gyro_rad_s=c.gyro_rad_s, delta_q_wxyz=dq)


@pytest.mark.parametrize("first", [None, 1, 7])
def test_streaming_gyro_picks_deltaq_as_the_batch_does_when_row_0_has_no_increment(first):
    """Both forms decide on the rows whose increments are used (row 1 on), so dq[0] = NaN still composes them."""
    c, b = _coning_block()
    batch = E.estimate("gyro", b, q0=c.q_true[0], rate_hz=1000.0)
    est = E.new_estimator("gyro", 1000.0, q0=c.q_true[0])
    dq = b.delta_q_wxyz
    cuts = [0, len(b)] if first is None else [0, first, first + 5, len(b)]
    q = np.vstack([est.update(b.t_s[a:z], b.gyro_rad_s[a:z], delta_q_wxyz=dq[a:z]) for a, z in zip(cuts, cuts[1:])])
    assert est.describe() == "gyro deltaq"
    assert np.abs(q - batch).max() < 1e-12
    assert np.degrees(quat.angle_between_rad(q, c.q_true)).max() < 1e-9


def test_streaming_gyro_without_increments_decides_causal4_after_a_one_row_first_read():
    c, b = _coning_block()
    whole = E.new_estimator("gyro", 1000.0, q0=c.q_true[0]).update(b.t_s, b.gyro_rad_s)
    est = E.new_estimator("gyro", 1000.0, q0=c.q_true[0])
    q = np.vstack([est.update(b.t_s[:1], b.gyro_rad_s[:1]), est.update(b.t_s[1:], b.gyro_rad_s[1:])])
    assert est.describe() == "gyro causal4"
    assert np.abs(q - whole).max() < 1e-12


def test_streaming_deltaq_holds_over_rows_without_an_increment():
    """Once deltaq is chosen, a later read without DeltaQ is a gap (orientation held), not an error; the rows after
    it compose as the batch ``deltaq`` method does with the rows it drops."""
    c, b = _coning_block()
    dq = b.delta_q_wxyz.copy()
    dq[500:510] = np.nan
    est = E.new_estimator("gyro", 1000.0, q0=c.q_true[0])
    q1 = est.update(b.t_s[:500], b.gyro_rad_s[:500], delta_q_wxyz=dq[:500])
    q2 = est.update(b.t_s[500:510], b.gyro_rad_s[500:510], delta_q_wxyz=None)     # a read without DeltaQ
    q3 = est.update(b.t_s[510:], b.gyro_rad_s[510:], delta_q_wxyz=dq[510:])
    np.testing.assert_array_equal(q2, np.tile(q1[-1], (10, 1)))
    batch = E.estimate("gyro", replace(b, delta_q_wxyz=dq), q0=c.q_true[0], method="deltaq")
    assert np.isnan(batch[500:510]).all()
    assert np.abs(np.vstack([q1, q3]) - batch[np.r_[0:500, 510:len(b)]]).max() < 1e-12
