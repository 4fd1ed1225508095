"""The integrator against the closed-form coning oracle, exact cases, gaps, and its batch/streaming twins."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from imurig import quat
from imurig.cli.bench.integrate import coning
from imurig.rig.estimate import integrate as I


def final_error_deg(q, q_true):
    return float(np.degrees(quat.angle_between_rad(q[-1], q_true[-1])))


def run(c, method, **kw):
    q, report = I.integrate(c.t_s, c.gyro_rad_s, method=method, q0=c.q_true[0], **kw)
    assert report.method == method and len(q) == len(c.t_s)
    return q


CASES = [(1.0, 10.0, 100.0, 20.0), (2.0, 30.0, 200.0, 20.0), (10.0, 5.0, 1000.0, 5.0), (0.5, 60.0, 100.0, 20.0)]


@pytest.mark.parametrize("freq_hz, half_angle_deg, rate_hz, duration_s", CASES)
def test_fourth_order_beats_zoh_by_100x_and_converges_at_fourth_order(freq_hz, half_angle_deg, rate_hz,
                                                                     duration_s):
    c = coning(freq_hz, half_angle_deg, rate_hz, duration_s)
    c2 = coning(freq_hz, half_angle_deg, 2 * rate_hz, duration_s)
    zoh = final_error_deg(run(c, "zoh"), c.q_true)
    assert zoh > 1e-3   # the drift the peers have is really there
    for method in ("causal4", "centred4"):
        err = final_error_deg(run(c, method), c.q_true)
        assert err * 100 < zoh, (method, err, zoh)
    # the centred default: halving the step divides the error by ~2^4
    ratio = final_error_deg(run(c, "centred4"), c.q_true) / final_error_deg(run(c2, "centred4"), c2.q_true)
    assert 12 < ratio < 22, ratio
    # whole-run worst error too, not just the end point
    worst = np.degrees(quat.angle_between_rad(run(c, "centred4"), c.q_true)).max()
    assert worst * 1000 < np.degrees(quat.angle_between_rad(run(c, "zoh"), c.q_true)).max()


def test_causal4_converges_at_fourth_order_once_started():
    """Causal has a lower-order first step (only two samples exist); its drift still falls as h^4."""
    errs = []
    for rate_hz in (200.0, 400.0):
        c = coning(2.0, 30.0, rate_hz, 20.0)
        errs.append(final_error_deg(run(c, "causal4"), c.q_true))
    assert 12 < errs[0] / errs[1] < 22


def test_design_figures_for_rate_and_increment_methods():
    """docs/rig.md's 60 s table: peers 0.107° at 1 Hz / 100 Hz; Ignagni 1.5e-6° there and 1.5e-5° at 10 Hz / 1 kHz."""
    c = coning(1.0, 10.0, 100.0, 60.0)
    assert final_error_deg(run(c, "zoh"), c.q_true) == pytest.approx(0.107, rel=0.01)
    assert final_error_deg(run(c, "centred4"), c.q_true) < 2.6e-4
    q, _ = I.integrate(c.t_s, None, delta_theta_rad=c.delta_theta_rad, q0=c.q_true[0])
    assert final_error_deg(q, c.q_true) == pytest.approx(1.5e-6, rel=0.05)
    c = coning(10.0, 10.0, 1000.0, 60.0)
    q, report = I.integrate(c.t_s, None, delta_theta_rad=c.delta_theta_rad, q0=c.q_true[0])
    assert report.method == "deltatheta"
    assert final_error_deg(q, c.q_true) == pytest.approx(1.5e-5, rel=0.05)
    assert np.degrees(quat.angle_between_rad(q, c.q_true)).max() < 2e-5   # every row, not only the triple ends


def test_ignagni_beats_uncorrected_and_miller_coefficients():
    c = coning(10.0, 10.0, 1000.0, 10.0)
    q, _ = I.integrate(c.t_s, None, method="deltatheta", delta_theta_rad=c.delta_theta_rad, q0=c.q_true[0])
    ignagni = final_error_deg(q, c.q_true)
    plain = quat.normalize(quat.multiply(c.q_true[0], I.prefix_product(quat.from_rotvec(c.delta_theta_rad[1:]))))
    assert ignagni * 1000 < final_error_deg(plain, c.q_true)
    # Miller's coefficients on the same triples (the 9/20, 27/40 terms replaced by 33/80, 57/80)
    th = c.delta_theta_rad[1:]
    n3 = len(th) // 3 * 3
    t1, t2, t3 = th[0:n3:3], th[1:n3:3], th[2:n3:3]
    phi = t1 + t2 + t3 + 33 / 80 * np.cross(t1, t3) + 57 / 80 * np.cross(t2, t3 - t1)
    miller = quat.normalize(quat.multiply(c.q_true[0], I.prefix_product(quat.from_rotvec(phi))))
    assert ignagni * 50 < float(np.degrees(quat.angle_between_rad(miller[-1], c.q_true[n3])))


def test_deltaq_increments_compose_exactly():
    c = coning(10.0, 30.0, 1000.0, 20.0)
    q, report = I.integrate(c.t_s, None, delta_q_wxyz=c.delta_q_wxyz, q0=c.q_true[0])
    assert report.method == "deltaq"
    assert np.degrees(quat.angle_between_rad(q, c.q_true)).max() < 1e-9
    qn, _ = I.integrate(c.t_s, None, delta_q_wxyz=c.delta_q_wxyz, q0=c.q_true[0], use_numba=False)
    assert np.degrees(quat.angle_between_rad(qn, c.q_true)).max() < 1e-9


@pytest.mark.parametrize("method", I.RATE_METHODS)
def test_constant_rate_is_exact(method):
    t = np.arange(2001) * 0.005
    w = np.array([0.3, -1.2, 2.0])
    q, _ = I.integrate(t, np.tile(w, (len(t), 1)), method=method, q0=quat.from_rotvec([0.1, 0.2, 0.3]))
    expected = quat.multiply(quat.from_rotvec([0.1, 0.2, 0.3]), quat.from_rotvec(w * t[:, None]))
    assert np.degrees(quat.angle_between_rad(q, expected)).max() < 1e-10


@pytest.mark.parametrize("method", I.RATE_METHODS)
def test_numba_and_numpy_paths_agree(method):
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.004, 0.006, 5000))   # jittered clock
    t[2000:] += 0.05                                  # and a gap
    w = rng.normal(size=(5000, 3))
    a, ra = I.integrate(t, w, method=method, use_numba=True)
    b, rb = I.integrate(t, w, method=method, use_numba=False)
    assert ra.gap_indices == rb.gap_indices == [2000]
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_jittered_clock_keeps_fourth_order():
    c = coning(2.0, 30.0, 200.0, 20.0)
    rng = np.random.default_rng(4)
    t = c.t_s + rng.uniform(-1e-3, 1e-3, len(c.t_s))   # ±20 % jitter; rates sampled at the jittered times
    t[0] = c.t_s[0]
    om, a = 2 * np.pi * 2.0, np.radians(30.0)
    w = om * np.column_stack([-np.sin(a) * np.sin(om * t), np.sin(a) * np.cos(om * t),
                              np.full(len(t), np.cos(a) - 1)])
    rz = lambda x: np.column_stack([np.cos(x / 2), 0 * x, 0 * x, np.sin(x / 2)])  # noqa: E731
    q_true = quat.multiply(quat.multiply(rz(om * t), [np.cos(a / 2), np.sin(a / 2), 0, 0]), rz(-om * t))
    zoh, _ = I.integrate(t, w, method="zoh", q0=q_true[0])
    c4, _ = I.integrate(t, w, method="centred4", q0=q_true[0])
    assert final_error_deg(c4, q_true) * 100 < final_error_deg(zoh, q_true)


def test_gaps_are_reported_and_held_across():
    t = np.arange(1000) * 0.01
    t[500:] += 0.2                     # 20 missing samples
    rng = np.random.default_rng(5)
    w = rng.normal(scale=0.5, size=(1000, 3))
    q, report = I.integrate(t, w, method="centred4")
    assert report.gap_indices == [500]
    assert report.gap_durations_s == [pytest.approx(0.21)]
    assert report.nominal_dt_s == pytest.approx(0.01)
    assert "1 gaps" in report.summary()
    # the step across is the hold rule
    held = quat.multiply(q[499], quat.from_rotvec(w[499] * 0.21))
    assert np.degrees(quat.angle_between_rad(q[500], held)) < 1e-12
    # and no stencil reaches across it: data after the gap does not change anything before it
    w2 = w.copy()
    w2[500:] *= -3
    q2, _ = I.integrate(t, w2, method="centred4")
    np.testing.assert_array_equal(q[:500], q2[:500])
    # a device counter jump (flag) is a gap even when the clock looks regular
    flags = np.zeros(1000, dtype=bool)
    flags[300] = True
    _, report = I.integrate(t, w, gap_before=flags)
    assert report.gap_indices == [300, 500]


def test_out_of_order_dropped_and_repeated_times_kept_and_counted():
    t = np.arange(100) * 0.01
    t = np.insert(t, 50, [0.495, 0.3])            # a repeat-ish late sample and an old one
    t = np.insert(t, 10, t[9])                    # an exact repeat
    w = np.ones((len(t), 3)) * 0.1
    w[20] = np.nan                                # a non-finite rate
    q, report = I.integrate(t, w)
    assert report.dropped_out_of_order == 1       # 0.3 after 0.49 (0.495 is later than 0.49: kept)
    assert report.repeated_times == 1             # the repeated 0.09: kept, a zero step, its neighbour's orientation
    assert report.dropped_invalid == 1
    assert len(q) == len(t) - 2 == len(report.kept_indices)
    assert np.all(np.diff(t[report.kept_indices]) >= 0)
    np.testing.assert_array_equal(q[10], q[9])


@pytest.mark.parametrize("method", I.STREAMING_METHODS)
def test_streaming_equals_batch_and_split_with_restored_state_equals_whole(method):
    c = coning(2.0, 30.0, 200.0, 10.0)
    t = c.t_s.copy()
    t[1000:] += 0.1                                                   # a gap
    w = c.gyro_rad_s + np.random.default_rng(6).normal(scale=0.01, size=c.gyro_rad_s.shape)
    bias = np.array([0.01, -0.02, 0.005])
    batch, report = I.integrate(t, w, method=method, q0=c.q_true[0], bias_rad_s=bias, nominal_dt_s=0.005)
    s = I.StreamingIntegrator(method=method, q0=c.q_true[0], bias_rad_s=bias, nominal_dt_s=0.005)
    whole = s.update_block(t, w)
    np.testing.assert_allclose(whole, batch, atol=1e-12)
    assert s.gaps == len(report.gap_indices) == 1
    # split at an arbitrary row, state saved (and pickled), restored into a fresh integrator
    first = I.StreamingIntegrator(method=method, q0=c.q_true[0], bias_rad_s=bias, nominal_dt_s=0.005)
    part1 = first.update_block(t[:777], w[:777])
    state = pickle.loads(pickle.dumps(first.state()))
    second = I.StreamingIntegrator(method=method, bias_rad_s=bias)
    second.restore(state)
    part2 = second.update_block(t[777:], w[777:])
    np.testing.assert_array_equal(np.vstack([part1, part2]), whole)
    # one sample at a time with plain floats gives the same
    s3 = I.StreamingIntegrator(method=method, q0=c.q_true[0], bias_rad_s=bias, nominal_dt_s=0.005)
    for i in range(len(t)):
        q = s3.update(float(t[i]), (float(w[i, 0]), float(w[i, 1]), float(w[i, 2])))
    np.testing.assert_array_equal(q, whole[-1])


def test_streaming_learns_the_nominal_step_keeps_repeats_drops_late():
    t = np.arange(300) * 0.01
    t[200:] += 0.5
    w = np.full((300, 3), 0.2)
    s = I.StreamingIntegrator()
    s.update_block(t, w)
    assert s.nominal_dt_s == pytest.approx(0.01) and s.gaps == 1
    before = s.q.copy()
    # a repeated time is a zero step (kept, nothing integrated), an earlier one is dropped
    assert np.array_equal(s.update(t[-1], (1.0, 2.0, 3.0)), before) and s.repeated == 1 and s.dropped == 0
    assert np.array_equal(s.update(t[-2], (1.0, 2.0, 3.0)), before) and s.dropped == 1
    with pytest.raises(ValueError, match="causal"):
        I.StreamingIntegrator(method="centred4")


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="expected one of"):
        I.integrate(np.arange(3.0), np.zeros((3, 3)), method="rk45")


def test_streaming_pure_python_kernel_equals_the_compiled_one():
    """Without numba the very same kernel source runs as Python: it must give the same orientations."""
    if not I.have_numba():
        pytest.skip("numba not installed: only the Python kernel exists")
    c = coning(2.0, 30.0, 200.0, 2.0)
    compiled = I.StreamingIntegrator(q0=c.q_true[0]).update_block(c.t_s, c.gyro_rad_s)
    s = I.StreamingIntegrator(q0=c.q_true[0])
    s._update = I._stream_update.py_func          # the per-sample path, as Python
    python = np.array([s.update(t, w).copy() for t, w in zip(c.t_s, c.gyro_rad_s)])
    np.testing.assert_allclose(python, compiled, atol=1e-14)
    assert np.degrees(quat.angle_between_rad(python[-1], c.q_true[-1])) < 1e-3   # and it integrates the cone


def test_per_sample_update_takes_numpy_rows_tuples_and_lists_alike():
    """The compiled entry point converts the scalars itself: every input form gives the same orientations, equal
    to the block update's, and a value that is no number is a TypeError (not garbage)."""
    c = coning(1.0, 20.0, 100.0, 1.0)
    block = I.StreamingIntegrator().update_block(c.t_s, c.gyro_rad_s)
    strided = np.asfortranarray(c.gyro_rad_s)             # rows that are not contiguous
    for rows in (c.gyro_rad_s, map(tuple, c.gyro_rad_s), c.gyro_rad_s.tolist(), strided):
        s = I.StreamingIntegrator()
        got = np.array([s.update(t, w).copy() for t, w in zip(c.t_s.tolist(), rows)])
        np.testing.assert_array_equal(got, block)
    with pytest.raises(TypeError):
        I.StreamingIntegrator().update(0.0, ("a", 0.0, 0.0))
    with pytest.raises(ValueError, match="rate rows"):
        I.StreamingIntegrator().update_block(c.t_s, c.gyro_rad_s[:-1])


NO_NUMBA_CHILD = r"""
import sys
import numpy as np
from imurig.rig.estimate import integrate as I
assert not I.have_numba()
ref = np.load(sys.argv[1])
t, w = ref["t"], ref["w"]
out = {m: I.integrate(t, w, method=m)[0] for m in I.RATE_METHODS}
out["deltaq"] = I.integrate(t, None, method="deltaq", delta_q_wxyz=ref["dq"])[0]
s = I.StreamingIntegrator()
out["stream"] = np.array([s.update(a, b).copy() for a, b in zip(t, w)])
out["stream_block"] = I.StreamingIntegrator().update_block(t, w)
np.savez(sys.argv[2], **out)
"""


def test_the_numpy_fallback_without_numba_gives_the_compiled_results(tmp_path):
    """numba is a core dependency, but a platform without its wheels runs the numpy path (``IMURIG_NO_NUMBA=1``
    forces it): in a fresh process every method, batch and streaming, matches the compiled kernels."""
    import os
    import subprocess
    import sys

    if not I.have_numba():
        pytest.skip("numba not installed: nothing compiled to compare with")
    c = coning(2.0, 30.0, 200.0, 5.0)
    t, w = c.t_s.copy(), c.gyro_rad_s.copy()
    t[500:] += 0.05                                       # and a gap
    np.savez(tmp_path / "in.npz", t=t, w=w, dq=c.delta_q_wxyz)
    env = dict(os.environ, IMURIG_NO_NUMBA="1")
    proc = subprocess.run([sys.executable, "-c", NO_NUMBA_CHILD, str(tmp_path / "in.npz"), str(tmp_path / "out.npz")],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    got = np.load(tmp_path / "out.npz")
    for m in I.RATE_METHODS:
        np.testing.assert_allclose(got[m], I.integrate(t, w, method=m)[0], atol=1e-12, err_msg=m)
    np.testing.assert_allclose(got["deltaq"], I.integrate(t, None, method="deltaq", delta_q_wxyz=c.delta_q_wxyz)[0],
                               atol=1e-12)
    compiled = I.StreamingIntegrator().update_block(t, w)
    np.testing.assert_allclose(got["stream"], compiled, atol=1e-12)
    np.testing.assert_allclose(got["stream_block"], compiled, atol=1e-12)
    # batch ≡ stream holds on the fallback too (causal4 is the stream's default)
    np.testing.assert_allclose(got["stream"], got["causal4"], atol=1e-12)


def test_docstring_examples_run():
    import doctest

    assert doctest.testmod(I, raise_on_error=True).attempted >= 1
