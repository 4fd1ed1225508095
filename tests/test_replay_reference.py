"""``imurig replay --reference`` takes what check takes: here the bundled marker capture made from BROAD trial 07's
optical pose (``replay_logs/broad07_markers.c3d``: a lab frame 70° from ENU, a cluster 64° from the IMU, frames
numbered from 0, so the clocks are 125 s apart). The replay finds the offset and the mount by itself (or takes
them from a check folder), and its total, heading and inclination errors are those of the same gyro estimate
against BROAD's own reference, which the markers were made from."""
from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from conftest import BROAD, BUNDLED_LOG, REPLAY_LOGS
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.drivers.replay import ReplayClock
from imurig.rig.check import metrics
from imurig.rig.estimate.integrate import integrate

MARKERS = REPLAY_LOGS / "broad07_markers.c3d"
TRIAL07 = BROAD / "07_undisturbed_fast_rotation_B.hdf5"
FIRST_TRIAL_S = 25.0              # the capture's frame 0 (replay_logs/make_broad_markers.py)


def _args(**extra) -> argparse.Namespace:
    base = dict(log=str(BUNDLED_LOG), port=None, rig=None, protocol=None, estimator="gyro", bias="none",
                reference=str(MARKERS), markers=None, marker_unit=None, lab_up="z", from_check=None,
                colour="error")
    base.update(extra)
    return argparse.Namespace(**base)


def _errors_until(args, t_s: float, says: list[str]):
    """(device time from the first sample, error rad) of every pose of the replay up to log time ``t_s``."""
    from imurig.cli.sessions.replay import replay_stream

    stream = replay_stream(args, ReplayClock(1.0, paused=True), say=says.append)
    stream.seek(t_s)
    f = stream.step()
    t0 = stream.sensors[stream.lead].t_first_s
    return f.t_s - t0, f.error_rad["body"]


def _offline(delay_s: float):
    """The same gyro estimate computed here from BROAD itself, with the IMU ``delay_s`` late on the optical clock
    (what the norm matching finds): causal4 from BROAD's reference at the first sample inside the capture, and
    its BROAD error angles against ``opt_quat`` (ENU) ``delay_s`` earlier, at every trial row from there."""
    from imurig.rig.check.align import interpolate_quat

    tr = read_broad(TRIAL07)
    first_frame_s = tr.t_s[int(np.ceil(FIRST_TRIAL_S * tr.rate_hz))]
    k0 = int(np.flatnonzero(tr.t_s - delay_s >= first_frame_s)[0])
    ref = interpolate_quat(tr.t_s, tr.opt_quat, tr.t_s[k0:] - delay_s)
    q, _ = integrate(tr.block.t_s[k0:], tr.block.gyro_rad_s[k0:], method="causal4", q0=ref[0])
    return k0, tr, metrics.error_angles(q, ref)


@pytest.mark.parametrize("kind", ["total", "heading", "inclination"])
def test_replay_errors_against_markers_are_those_against_broad(kind):
    says: list[str] = []
    colour = {"total": "error", "heading": "heading-error", "inclination": "inclination-error"}[kind]
    t_rel, err = _errors_until(_args(colour=colour), 80.0, says)
    line = next(s for s in says if "clock offset" in s)
    assert "found" in line                                        # no hint given
    offset_s = float(line.split("clock offset ")[1].split(" s")[0])
    delay_s = -(offset_s + 125.0)                                 # the clocks are 125 s apart, plus the gyro's lag
    assert 3.5e-3 < delay_s < 5.5e-3                              # docs/check.md: 4.16-4.17 ms on these trials
    k0, tr, e = _offline(delay_s)
    rows = np.rint(t_rel * tr.rate_hz).astype(int)                # the log's sample k is the trial's row k
    ok = np.isfinite(err) & (rows >= k0) & tr.movement[np.clip(rows, 0, len(tr.movement) - 1)]
    assert ok.sum() > 8000
    expected = getattr(e, f"{kind}_rad")[rows[ok] - k0]
    diff_deg = np.degrees(np.abs(err[ok] - expected))
    # What is left: the markers' noise (0.3 mm on a 0.1 m cluster), the fitted mount, the 95 Hz capture.
    assert np.median(diff_deg) < 0.2 and np.percentile(diff_deg, 95) < 0.6, (np.median(diff_deg),)
    assert np.degrees(np.nanmax(expected)) > 1.0                 # there is an error to see


def test_replay_takes_the_offset_and_mount_from_a_check_folder(cli, tmp_path):
    out = tmp_path / "check"
    cli("check", str(BUNDLED_LOG), "-r", str(MARKERS), "-o", str(out), "--estimator", "gyro", "--no-ribbon")
    m = json.loads((out / "metrics.json").read_text())
    assert m["time_offset_s"] == pytest.approx(-125.0, abs=0.01)
    found_says, given_says = [], []
    t_found, e_found = _errors_until(_args(), 60.0, found_says)
    t_given, e_given = _errors_until(_args(from_check=str(out)), 60.0, given_says)
    assert any("from " + str(out / "metrics.json") in s for s in given_says)
    np.testing.assert_array_equal(t_found, t_given)
    ok = np.isfinite(e_found) & np.isfinite(e_given)
    assert ok.sum() > 5000
    assert np.degrees(np.max(np.abs(e_found[ok] - e_given[ok]))) < 0.05    # the same alignment, found twice


def test_the_replay_command_draws_the_error_against_markers(cli, tmp_path):
    from PIL import Image

    png = tmp_path / "err.png"
    proc = cli("replay", str(BUNDLED_LOG), "--reference", str(MARKERS), "--colour", "heading-error",
               "--screenshot", str(png), "--at", "70", "--size", "480x360", "--trail-s", "20")
    assert "clock offset -125.00" in proc.stderr
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    saturation = (img.max(axis=-1) - img.min(axis=-1)) / np.maximum(img.max(axis=-1), 1)
    assert (saturation[:, :400] > 0.35).mean() > 0.005
    bad = cli("replay", str(BUNDLED_LOG), "--from-check", str(tmp_path), "--screenshot", str(png), check=False)
    assert bad.returncode == 1 and "--from-check needs --reference" in bad.stderr
