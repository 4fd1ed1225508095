"""``imurig noise`` and rig/calibration/allan.py: the overlapping Allan deviation and its noise figures, against a
synthetic truth, against allantools on real static stretches (BROAD's rest phases), its speed, and bad input.

Synthetic truth: a rate series ``y = w + f + r`` at ``FS`` Hz, the three terms of IEEE Std 952's model, each with
its coefficient as the truth:

- white noise ``w``: samples of standard deviation ``N √FS``, so that ``σ²(τ) = N²/τ`` (N, rad/√s);
- bias instability ``f``: flicker noise of two-sided PSD ``B² / (2π f)``, made by Kasdin and Walter's method
  (white noise of variance B² filtered by the fractional integrator ``h_0 = 1, h_k = h_{k-1} (k - ½) / k``), whose
  Allan deviation is flat at ``√(2 ln 2 / π) B = 0.664 B`` (B, rad/s);
- rate random walk ``r``: a random walk of steps ``K √dt``, so that ``σ²(τ) = K² τ / 3`` (K, rad/s/√s).
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from conftest import BROAD, BUNDLED_LOG, ROOT, run_cli
from imurig.drivers.broad import read_broad
from imurig.drivers.sample import FLAG_GAP_BEFORE, FLAG_HOST_TIME, SampleBlock
from imurig.errors import InputError
from imurig.rig.calibration.allan import FLICKER_FACTOR, equivalent_dof, fit_noise, octave_m, overlapping_adev
from imurig.rig.calibration.noise import datasheet_figures, noise_report, still_stretches

allantools = pytest.importorskip("allantools")

TRIAL02 = BROAD / "02_undisturbed_slow_rotation_B.hdf5"
TRIAL07 = BROAD / "07_undisturbed_fast_rotation_B.hdf5"
FS = 100.0
# a gyro of 0.1 °/√h, 8.9 °/h, 198 °/h/√h (white and flicker cross near τ = 1 s, flicker and rate random
# walk near τ = 10 s, so that two hours show all three)
N_TRUE = 0.1 / 60 * math.pi / 180
B_TRUE = N_TRUE / math.sqrt(0.441)
K_TRUE = B_TRUE * math.sqrt(1.32 / 10.0)


def _flicker(rng, n: int, b: float) -> np.ndarray:
    """Flicker rate noise of two-sided PSD ``B²/(2π f)`` (Kasdin & Walter 1992, α = 1)."""
    k = np.arange(1, n)
    h = np.concatenate([[1.0], np.cumprod((k - 0.5) / k)])
    size = 1 << int(math.ceil(math.log2(2 * n)))
    return np.fft.irfft(np.fft.rfft(rng.standard_normal(n) * b, size) * np.fft.rfft(h, size), size)[:n]


def _synthetic(seed: int, seconds: float, n_true=N_TRUE, b_true=B_TRUE, k_true=K_TRUE) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    white = rng.standard_normal(n) * n_true * math.sqrt(FS)
    walk = np.cumsum(rng.standard_normal(n)) * k_true * math.sqrt(1.0 / FS)
    return white + _flicker(rng, n, b_true) + walk


def _rest_of(trial) -> slice:
    """BROAD's own first rest phase (its ``movement`` flag) of a trial."""
    moving = np.asarray(trial.movement, dtype=bool)
    return slice(0, int(np.argmax(moving)))


def test_figures_are_within_10_percent_of_the_synthetic_truth():
    """Two hours at 100 Hz, three gyro axes of one truth (three seeds), and a still accelerometer (gravity on z and
    the same series reversed in time and scaled to m/s²): every figure of every axis within 10 % of its truth, and
    every term shown."""
    gyro = np.column_stack([_synthetic(seed, 7200.0) for seed in (1, 2, 3)])
    scale = 1e-4 / N_TRUE                            # accelerometer: N = 1e-4 m/s/√s (6 m/s/√h · 1e-3: a good MEMS)
    accel = gyro[::-1, [1, 2, 0]] * scale + [0.0, 0.0, 9.81]
    t = np.arange(len(gyro)) / FS
    report = noise_report(SampleBlock(t_s=t, gyro_rad_s=gyro, accel_m_s2=accel, sensor_id="synthetic"))
    assert [s.sensor for s in report.sensors] == ["gyro", "accel"]
    for sensor, unit_scale in zip(report.sensors, (1.0, scale)):
        for axis in sensor.axes:
            found = np.array([axis.white, axis.bias_instability, axis.rate_random_walk]) / unit_scale
            error = found / [N_TRUE, B_TRUE, K_TRUE] - 1
            print(f"{sensor.sensor}: N, B, K relative to the truth {np.round(error, 3)}")
            assert np.all(np.abs(error) < 0.10), error
            assert axis.resolved == (True, True, True)
            assert axis.tau_s[0] == pytest.approx(1 / FS) and axis.tau_s[-1] <= 7200.0 / 8
            assert np.allclose(np.diff(np.log2(axis.tau_s)), 1.0)           # octave-spaced
    figures = datasheet_figures("gyro", report.sensors[0].axes[0])
    assert figures["angle random walk"][0] == pytest.approx(0.1, rel=0.1)
    assert figures["angle random walk"][1] == "°/√h"
    assert figures["bias instability"][0] == pytest.approx(B_TRUE * 180 / math.pi * 3600, rel=0.1)
    assert figures["rate random walk"][1] == "°/h/√h"


def test_the_graphical_minimum_is_above_the_truth_where_the_terms_overlap():
    """Why the figures are fitted: on the same series the curve's minimum / 0.664 (the graphical reading) lies
    well above B, white noise and rate random walk adding to the flat part; the fit does not."""
    y = _synthetic(7, 3600.0)
    m = octave_m(len(y))
    adev, _ = overlapping_adev(y, FS, m)
    _, b, _ = fit_noise(m / FS, adev, equivalent_dof(len(y), m))
    graphical = adev.min() / FLICKER_FACTOR
    assert graphical / B_TRUE - 1 > 0.15
    assert abs(b / B_TRUE - 1) < 0.1


def _broad_rest():
    trial = read_broad(TRIAL02)
    rest = _rest_of(trial)
    return trial, np.column_stack([trial.block.gyro_rad_s[rest], trial.block.accel_m_s2[rest]])


def test_allan_deviation_matches_allantools_on_a_broad_rest_phase():
    """BROAD trial 02's first rest (40 s at 285.7 Hz, gyro and accelerometer): the same curve as allantools'
    overlapping estimator at the same octave τ (within 2 %; it is the same sum, so to rounding), and the same
    figures fitted to either curve."""
    trial, still = _broad_rest()
    m = octave_m(len(still))
    tau = m / trial.rate_hz
    ours, _ = overlapping_adev(still, trial.rate_hz, m)
    dof = equivalent_dof(len(still), m)
    for j in range(still.shape[1]):
        taus, theirs, _, _ = allantools.oadev(still[:, j], rate=trial.rate_hz, data_type="freq", taus=tau)
        assert np.allclose(taus, tau)
        assert np.max(np.abs(ours[:, j] / theirs - 1)) < 0.02
        assert np.max(np.abs(ours[:, j] / theirs - 1)) < 1e-9
        assert np.allclose(fit_noise(tau, ours[:, j], dof), fit_noise(tau, theirs, dof), rtol=0.02)


def test_at_least_as_fast_as_allantools_on_the_same_array():
    """The same real array (BROAD 02's rest: 11 449 samples × 6 columns, gyro and accelerometer), the same octave
    τ, the same overlapping estimator; each run is 10 calls; worst of three runs, alternating."""
    trial, still = _broad_rest()
    m = octave_m(len(still))
    tau = m / trial.rate_hz
    columns = [np.ascontiguousarray(still[:, j]) for j in range(still.shape[1])]

    def theirs():
        for _ in range(10):
            for c in columns:
                allantools.oadev(c, rate=trial.rate_hz, data_type="freq", taus=tau)

    def ours():
        for _ in range(10):
            overlapping_adev(still, trial.rate_hz, m)

    runs = {"allantools": [], "imurig": []}
    for _ in range(3):
        for name, call in (("allantools", theirs), ("imurig", ours)):
            start = time.perf_counter()
            call()
            runs[name].append(time.perf_counter() - start)
    worst = {name: max(v) for name, v in runs.items()}
    print(f"10 x oadev of {still.shape} at {len(m)} τ, worst of 3: allantools {worst['allantools'] * 1e3:.1f} ms, "
          f"imurig {worst['imurig'] * 1e3:.1f} ms ({worst['allantools'] / worst['imurig']:.1f}x)")
    assert worst["imurig"] <= worst["allantools"]


def test_the_allan_bench_times_both_tools_on_the_same_rest():
    """cli/bench/allan.py (``python -m imurig.cli.bench.allan``) on one bundled rest: both tools timed, same curve."""
    from imurig.cli.bench import allan as bench

    trial, still = _broad_rest()
    row = bench.measure(still, trial.rate_hz)
    assert row["samples"] == len(still) and row["columns"] == 6 and row["taus"] == len(octave_m(len(still)))
    assert row["max_rel_diff"] < 1e-9 and row["imurig_s"] > 0 and row["allantools_s"] > 0


def test_noise_command_on_the_bundled_recording(tmp_path):
    """``imurig noise`` on the bundled Xsens recording's longest still stretch (the bytes of BROAD trial 07, float32,
    its clock from 100 s): the JSON and the plot; the stretch and figures are those of the library on the trial's
    HDF5 (its final rest), to float32's rounding; the table gives datasheet units and SI."""
    png = tmp_path / "allan.png"
    proc = run_cli("noise", str(BUNDLED_LOG), "--window", "longest", "-o", str(png), "--json")
    data = json.loads(proc.stdout)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    trial = read_broad(TRIAL07)
    stretch = still_stretches(trial.block)[0]
    assert stretch[1] - stretch[0] > 35.0 and stretch[0] > 100.0          # the final rest, not the first
    assert (data["t0_s"] - 100.0, data["t1_s"] - 100.0) == pytest.approx(stretch, abs=0.01)
    report = noise_report(trial.block, window_s=stretch)
    for sensor in report.sensors:
        for name, axis in zip("xyz", sensor.axes):
            got = data["sensors"][sensor.sensor]["axes"][name]
            assert got["white"] == pytest.approx(axis.white, rel=1e-3)
            assert np.allclose(got["adev"], axis.adev, rtol=1e-3)
    gyro_x = data["sensors"]["gyro"]["axes"]["x"]
    assert gyro_x["datasheet"]["angle random walk"]["unit"] == "°/√h"
    assert 0.05 < gyro_x["datasheet"]["angle random walk"]["value"] < 2.0     # a MEMS gyro
    assert gyro_x["resolved"]["angle random walk"] is True
    assert gyro_x["resolved"]["rate random walk"] is False                   # 38 s cannot show it
    text = run_cli("noise", str(TRIAL02), "--window", "0,39").stdout
    assert "gyro x: angle random walk" in text and "°/√h" in text and "rad/√s" in text
    assert "accel z: velocity random walk" in text and "m/s/√h" in text and "µg" in text


def test_a_moving_static_recording_is_refused_in_one_line_and_nothing_is_written(tmp_path):
    """A BROAD trial read whole moves after its rest: one line saying where, and the still stretch to give, which
    is BROAD's own rest phase (its movement flag) to within a second; no plot written."""
    png = tmp_path / "allan.png"
    proc = run_cli("noise", str(TRIAL02), "-o", str(png), check=False)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "moves" in lines[0] and "--window" in lines[0], proc.stderr
    assert not png.exists() and proc.stdout == ""
    trial = read_broad(TRIAL02)
    rest_end_s = _rest_of(trial).stop / trial.rate_hz
    t0, t1 = still_stretches(trial.block)[0]
    assert t0 == 0.0 and abs(t1 - rest_end_s) < 1.5
    assert f"--window {t0:.1f},{t1:.1f}" in lines[0]


def test_too_short_for_the_tau_asked_is_refused(tmp_path):
    png = tmp_path / "allan.png"
    proc = run_cli("noise", str(TRIAL02), "--window", "0,39", "--max-tau", "20", "-o", str(png), check=False)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("imurig noise: error: --max-tau:"), proc.stderr
    assert "160 s" in lines[0] and not png.exists()
    proc = run_cli("noise", str(TRIAL02), "--window", "0,0.1", check=False)
    assert proc.returncode == 1 and "too short" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


VN100 = ROOT / "tests" / "data" / "vectornav" / "vn100_binary_packets_F00294.bin"
WITMOTION = ROOT / "tests" / "data" / "witmotion" / "wt901blecl50_ble_0x61_frames.bin"


def test_a_raw_capture_is_measured_and_a_too_short_one_refused():
    """A raw byte capture (VectorNav VN-100, 99 samples; a bare capture has no receive times, so they are paced by
    its bytes, flagged as host times): a curve of 4 octaves from one sample's τ; WitMotion's 29 BLE frames are too
    short for one, said in one line."""
    data = json.loads(run_cli("noise", str(VN100), "--protocol", "vectornav", "--json").stdout)
    assert data["samples"] == 99
    tau = data["sensors"]["gyro"]["axes"]["x"]["tau_s"]
    assert tau[0] == pytest.approx(1 / data["rate_hz"]) and len(tau) == 4
    proc = run_cli("noise", str(WITMOTION), "--protocol", "witmotion-ble", check=False)
    assert proc.returncode == 1 and "too short for an Allan curve" in proc.stderr
    assert len([line for line in proc.stderr.splitlines() if line.startswith("imurig noise: error:")]) == 1


def test_host_receive_times_in_bursts_give_the_mean_rate_and_a_flagged_gap_is_refused():
    """Host times come one per read (here 16 samples share each): the rate is the mean pace, and white noise of
    N gives N back; a sample the decoder flags as after a gap is refused, naming its time."""
    rng = np.random.default_rng(11)
    n, fs, white = 64_000, 200.0, 1e-3
    t = np.repeat(np.arange(n // 16) * 16 / fs, 16)
    block = SampleBlock(t_s=t, gyro_rad_s=rng.standard_normal((n, 3)) * white * math.sqrt(fs),
                        flags=np.full(n, FLAG_HOST_TIME))
    report = noise_report(block)
    assert report.rate_hz == pytest.approx(fs, rel=1e-3)
    assert all(abs(a.white / white - 1) < 0.05 for a in report.sensors[0].axes)
    flags = block.flags.copy()
    flags[30_000] |= FLAG_GAP_BEFORE
    with pytest.raises(InputError, match="missing before"):
        noise_report(SampleBlock(t_s=t, gyro_rad_s=block.gyro_rad_s, flags=flags))
    even = np.arange(n) / fs
    even[40_000:] += 0.5                                  # a device clock with a half-second hole
    with pytest.raises(InputError, match="a gap of 0.505 s"):
        noise_report(SampleBlock(t_s=even, gyro_rad_s=block.gyro_rad_s))
