"""A rest window the user names (``--bias rest:T0,T1``, ``calibrate --static T0,T1``) where the sensor moves was
accepted without a word (BROAD RMSE 131°); now it is refused naming the window. Real BROAD data."""
from __future__ import annotations

import numpy as np
import pytest

from _check_helpers import rot
from _hinge_truth import make_hinge_truth, rig_text
from conftest import BROAD, run_cli
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.errors import InputError
from imurig.rig.mount_calibration import calibrate
from imurig.rig.estimate.bias import bias_from_window
from imurig.rig.model import load_rig

TRIAL = BROAD / "07_undisturbed_fast_rotation_B.hdf5"


def test_a_moving_bias_window_is_refused_and_a_rest_one_kept():
    block = read_broad(TRIAL).block
    rest = bias_from_window(block.t_s, block.gyro_rad_s, 2.0, 20.0)     # the trial's initial rest
    assert np.linalg.norm(rest.bias_rad_s) < 0.02
    with pytest.raises(InputError, match=r"rest window 30-40 s: the sensor moves there \(mean \|ω\| 9\.\d+ rad/s"):
        bias_from_window(block.t_s, block.gyro_rad_s, 30.0, 40.0)
    # half rest, half motion: still refused
    with pytest.raises(InputError, match="rest window 20-32 s: the sensor moves there"):
        bias_from_window(block.t_s, block.gyro_rad_s, 20.0, 32.0)


def test_integrate_with_a_moving_rest_window_is_one_line(tmp_path):
    proc = run_cli("integrate", str(TRIAL), "--bias", "rest:30,40", "--q0", "ref", "-o", str(tmp_path / "q.csv"),
                   check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("imurig integrate: error: --bias: rest window 30-40 s")
    assert not (tmp_path / "q.csv").exists()


def test_calibrate_with_a_moving_static_window_is_refused(tmp_path):
    hinge = make_hinge_truth()
    prior_p = quat.multiply(rot([20, -10, 25]), hinge.q_body_sensor["thigh"])
    prior_c = quat.multiply(rot([-15, 30, 5]), hinge.q_body_sensor["shank"])
    src = tmp_path / "leg.toml"
    src.write_text(rig_text(hinge, prior_p, prior_c))
    rig = load_rig(src)
    found = calibrate(rig, hinge.blocks).static_window_s
    t0, t1 = found[0] + 0.5, found[0] + 3.0
    kept = calibrate(rig, hinge.blocks, static_s=(t0, t1))                 # inside the rest: used as before
    assert kept.static_window_s == (t0, t1)
    moving = (found[1] + 5.0, found[1] + 15.0)
    with pytest.raises(InputError, match=rf"static window {moving[0]:g}-{moving[1]:g} s: sensor \w+ moves there "
                                         rf"\(only \d+% of its samples are still"):
        calibrate(rig, hinge.blocks, static_s=moving)
