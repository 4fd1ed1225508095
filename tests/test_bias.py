"""Gyro bias from rest: synthetic rest recovered, motion refused, and the real BROAD rest phases."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import BROAD
from imurig.errors import InputError
from imurig.rig.estimate.bias import estimate_bias, find_rest, resolve_bias


def synthetic(rate_hz=200.0, rest_s=3.0, seed=0):
    """Motion, then ``rest_s`` of rest with a known bias and noise, then motion again."""
    rng = np.random.default_rng(seed)
    bias = np.array([0.012, -0.034, 0.021])
    n_move, n_rest = int(2 * rate_hz), int(rest_s * rate_hz)
    t = np.arange(2 * n_move + n_rest) / rate_hz
    move = lambda n: np.column_stack([np.sin(np.arange(n) / 20.0), np.cos(np.arange(n) / 15.0),  # noqa: E731
                                      0.5 * np.ones(n)])
    g = np.vstack([move(n_move), np.zeros((n_rest, 3)), move(n_move)]) + bias
    g += rng.normal(scale=0.004, size=g.shape)
    return t, g, bias, (n_move, n_move + n_rest)


def test_bias_from_a_synthetic_rest_is_recovered():
    t, g, bias, (start, stop) = synthetic()
    est = estimate_bias(t, g)
    assert est.source == "rest"
    np.testing.assert_allclose(est.bias_rad_s, bias, atol=0.004 / np.sqrt(500) * 5)
    rows = find_rest(t, g)
    assert start - 1 <= rows[0] <= start + 1 and stop - 1 <= rows[1] <= stop + 1
    assert "from rest" in est.summary()


def test_short_rest_is_not_rest_and_the_error_says_what_to_do():
    t, g, _, _ = synthetic(rest_s=0.6)
    with pytest.raises(InputError, match="rest:T0,T1"):
        estimate_bias(t, g)
    assert estimate_bias(t, g, min_rest_s=0.5).samples > 0


@pytest.mark.parametrize("spec, source", [("none", "none"), ("0.1,0.2,0.3", "given"), ("rest:2.5,4.5", "window"),
                                          ("auto", "rest")])
def test_resolve_bias_options(spec, source):
    t, g, bias, _ = synthetic()
    est = resolve_bias(spec, t, g)
    assert est.source == source
    if source in ("window", "rest"):
        np.testing.assert_allclose(est.bias_rad_s, bias, atol=1e-3)


@pytest.mark.parametrize("spec", ["1,2", "fast", "rest:1"])
def test_bad_bias_option(spec):
    t, g, _, _ = synthetic()
    with pytest.raises(InputError, match="--bias"):
        resolve_bias(spec, t, g)


def test_broad_trials_start_with_a_long_rest():
    from imurig.drivers.broad import read_broad

    trial = read_broad(BROAD / "07_undisturbed_fast_rotation_B.hdf5")
    est = estimate_bias(trial.t_s, trial.block.gyro_rad_s)
    assert est.t_start_s == 0.0 and est.t_end_s > 10.0
    assert trial.movement[:int(est.t_end_s * trial.rate_hz) - int(trial.rate_hz)].sum() == 0  # inside no movement
    assert 0.002 < np.linalg.norm(est.bias_rad_s) < 0.02   # a real MEMS bias: small, not zero
