"""imurig's exported ``.sto`` through OpenSim's own IMU workflow (OpenSense): ``IMUPlacer``, then
``IMUInverseKinematicsTool``, on a model built from the rig file (tests/_opensim_model.py).

The rig is the known-truth hinge of tests/_hinge_truth.py: BROAD trial 07's real IMU on a thigh (its optical
orientation the truth), a shank hinged to it swinging up to 70°, recorded as two Xsens ports. ``imurig export``
writes the ``.sto`` (and the CSV with ``shank_flexion_deg``) with its default tare, for the default estimator
(``auto``: VQF with the joint heading) and ``gyro``. OpenSense reads the ``.sto`` with
``sensor_to_opensim_rotations`` = −90° about x (imurig's world is z up, OpenSim's ground y up), places each IMU
on its body from the first row with the model's default pose (the rig's ``pose``) as the calibration pose, and
solves every row. Its knee coordinate must agree with imurig's flexion within 0.02° once the constant offset of
that first-row placement is taken out (predicted from the placed frames; 0.25° at most here), and both with the
truth as well as the estimator does (the test says why).

    python tests/test_opensim_ik.py      # the figure docs/opensim_ik_knee.png, and the figures printed
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _hinge_truth import make_hinge_truth, rig_text  # noqa: E402
from _opensim_model import opensense_ik, rig_model  # noqa: E402
from conftest import REPLAY_LOGS, run_cli  # noqa: E402
from imurig import quat  # noqa: E402
from imurig.rig.joints import rms  # noqa: E402
from imurig.rig.model import load_rig  # noqa: E402

sys.path.insert(0, str(REPLAY_LOGS))
from make_broad_recording import encode_stream, write_recording  # noqa: E402

ESTIMATORS = ("auto", "gyro")
FIGURE = Path(__file__).resolve().parents[1] / "docs" / "opensim_ik_knee.png"


def truth_flexion_deg(t_s: np.ndarray) -> np.ndarray:
    """The hinge's flexion (degrees) at the trial times ``t_s``, as tests/_hinge_truth.py makes it."""
    move = np.clip((t_s - 30.0) / 3.0, 0.0, 1.0)
    return np.degrees(move * np.radians(35.0) * (1.0 - np.cos(2 * np.pi * 0.6 * (t_s - 30.0)))
                      + move * np.radians(8.0) * np.sin(2 * np.pi * 1.7 * (t_s - 30.0) + 1.0))


def run_hinge(tmp: Path) -> dict:
    """Record the known hinge, export it (``.sto`` and CSV per estimator), build the model and run OpenSense on
    each ``.sto``. Returns the truth, the rig and per estimator the ``.mot`` times, OpenSim's knee, imurig's
    flexion and the truth on those times (degrees), and the IMU frames IMUPlacer placed."""
    truth = make_hinge_truth(t0_s=15.0, t1_s=60.0)
    rec = tmp / "hinge.mcap"
    streams = [encode_stream(b.gyro_rad_s, b.accel_m_s2, None, 285.714, 1_000_000 + k * 3_700_000)
               for k, b in enumerate(truth.blocks.values())]
    write_recording(rec, list(truth.blocks), streams, {"protocol": "xsens,xsens", "ports": ",".join(truth.blocks)},
                    "test")
    # the hinge axis given (the truth's, z): the default estimator then holds the shank's heading by the joint
    rig_file = tmp / "leg.toml"
    rig_file.write_text(rig_text(truth, truth.q_body_sensor["thigh"], truth.q_body_sensor["shank"])
                        .replace("hinge = true", "hinge = true\nhinge_axis = [0.0, 0.0, 1.0]"))
    rig = load_rig(rig_file)
    model = tmp / "leg.osim"
    coordinates = rig_model(rig, model)
    t_truth = truth.blocks["thigh"].t_s
    runs = {}
    for estimator in ESTIMATORS:
        sto, csv = tmp / f"leg_{estimator}.sto", tmp / f"leg_{estimator}.csv"
        for out in (sto, csv):
            run_cli("export", str(rec), "--rig", str(rig_file), "-o", str(out), "--estimator", estimator)
        with open(csv) as f:
            header = f.readline().strip().split(",")
        table = np.loadtxt(csv, delimiter=",", skiprows=1)
        ik = opensense_ik(model, sto, tmp, (0.0, float(table[-1, 0])))
        imurig = np.interp(ik.t_s, table[:, 0], table[:, header.index("shank_flexion_deg")])
        runs[estimator] = {"t_s": ik.t_s, "opensim": ik.coordinates[coordinates["shank"]], "imurig": imurig,
                           "truth": truth_flexion_deg(ik.t_s + t_truth[0]), "placed": ik.placed, "sto": sto,
                           "in_degrees": ik.in_degrees}
    return {"truth": truth, "rig": rig, "model": model, "runs": runs}


def placement_offset_deg(rig, placed: dict[str, np.ndarray], child: str) -> float:
    """What IMUPlacer's placements (``q_body_sensor`` by body) add to a hinge angle against the rig's mounts, to
    first order: their turns ``φ`` (each placed ⊗ mount⁻¹, in the body frame) along the axis, parent's − child's
    (degrees)."""
    body = rig.body(child)
    phi = {b: quat.as_rotvec(quat.multiply(placed[b], quat.conjugate(rig.body(b).q_body_sensor)))
           for b in (body.parent, child)}
    return float(np.degrees(body.hinge_axis @ (phi[body.parent] - phi[child])))


def test_opensense_ik_knee_agrees_with_the_export_and_the_truth(tmp_path):
    """For both estimators: every row solved, and OpenSim's knee − imurig's flexion is the constant offset of
    IMUPlacer's placement (predicted from its placed frames within 0.002°) within 0.02°, and within 0.3° in all;
    both within 1.5° RMS of the truth (the estimator's error), OpenSim's RMS within 0.15° of imurig's.

    Why: both read the same orientations; what is left is how each turns two orientations into one angle.
    (1) IMUPlacer places each IMU from the first row, the model's default pose (the rig's ``pose``) being the
    calibration pose; imurig takes the rig's mounts. The export's tare puts the bodies in the pose 0.5 s into the
    first rest (not at the first row), and a filter's tare turns only its heading (its inclination is gravity's),
    so each placement differs from the mount by what the sensor moved, or the filter's inclination erred, at the
    first row: ≤ 0.03° for gyro, up to 0.46° for VQF just after its start. That is a constant offset of the knee
    (0.02° gyro, 0.25° auto), predicted here from OpenSim's placed frames. (2) OpenSim's IK fits the pin by
    equal-weight least squares on both IMUs' orientations where imurig takes the twist of their relative rotation
    about the axis: the two differ at second order in what is not a hinge in the estimates (their relative error
    is ~1–3°): ≤ 0.006° here. The placement also checks the frame: with ``sensor_to_opensim_rotations`` of −90°
    about x the IMUs land on the rig's mounts (within the first row's error); read as y up, 90° off."""
    pytest.importorskip("opensim", reason="OpenSim's IMU workflow (extra 'peers') reads the .sto")
    result = run_hinge(tmp_path)
    rig = result["rig"]
    for estimator, run in result["runs"].items():
        t, opensim, imurig, truth = run["t_s"], run["opensim"], run["imurig"], run["truth"]
        sto_rows = np.loadtxt(run["sto"], skiprows=6, usecols=0)
        assert len(t) == len(sto_rows) and np.allclose(t, sto_rows, atol=1e-6), f"{estimator}: IK skipped rows"
        assert run["in_degrees"]
        assert np.ptp(truth) > 60                                # the knee really moves
        for body in ("thigh", "shank"):
            error = np.degrees(quat.angle_between_rad(run["placed"][body], rig.body(body).q_body_sensor))
            assert error < (0.05 if estimator == "gyro" else 1.0), (estimator, body, error)
        d = opensim - imurig
        offset = placement_offset_deg(rig, run["placed"], "shank")
        assert abs(np.median(d) - offset) < 0.002, (estimator, np.median(d), offset)
        assert np.max(np.abs(d - offset)) < 0.02, (estimator, np.max(np.abs(d - offset)))
        assert np.max(np.abs(d)) < 0.3, (estimator, np.max(np.abs(d)))
        assert rms(imurig - truth) < 1.5, (estimator, rms(imurig - truth))
        assert abs(rms(opensim - truth) - rms(imurig - truth)) < 0.15, estimator
    placed = opensense_ik(result["model"], result["runs"]["gyro"]["sto"], tmp_path, None,
                          sensor_to_opensim=None).placed
    for body in ("thigh", "shank"):
        assert np.degrees(quat.angle_between_rad(placed[body], rig.body(body).q_body_sensor)) > 80


def test_opensense_places_and_solves_the_full_body(tmp_path):
    """The bundled full-body recording (16 IMUs, ball joints and four hinges; no truth): IMUPlacer places all 16
    from the export's ``.sto``, IK solves a walking stretch (40–43 s), and each knee and elbow follows imurig's
    flexion within 2.5° beyond the placement's offset (predicted within 1°; measured 0.7° and 1.7° at most).

    The offsets are large here (−3.9° to +2.7° predicted, −4.2° to +3.1° measured: IMUPlacer's frames are 2–21°
    from the rig's hand-tuned mounts, the subject's first row not being the rig's idealised pose): OpenSense
    calibrates the mounts from the data, imurig's CSV trusts the rig file. Beyond the offset the two differ at
    second order in those 2–21° turned by flexions of up to 130°, and by what in a real knee or elbow is not a hinge
    (IK's least squares against imurig's twist)."""
    pytest.importorskip("opensim", reason="OpenSim's IMU workflow (extra 'peers') reads the .sto")
    from imurig.rig.export import export_rig, write_sto

    rig = load_rig(REPLAY_LOGS / "full_body.toml")
    data = export_rig(rig, REPLAY_LOGS / "full_body_xsens.mcap")      # what `imurig export` does, once
    sto, model = tmp_path / "body.sto", tmp_path / "body.osim"
    write_sto(sto, rig, data)
    coordinates = rig_model(rig, model)
    ik = opensense_ik(model, sto, tmp_path, (40.0, 43.0))
    assert set(ik.placed) == {b.name for b in rig.bodies}
    assert len(ik.t_s) == int(((data.t_s >= 40.0) & (data.t_s <= 43.0 + 1e-9)).sum())
    assert set(coordinates) == {"lower_leg_left", "lower_leg_right", "forearm_left", "forearm_right"}
    for child, name in coordinates.items():
        imurig = np.interp(ik.t_s, data.t_s, data.angles_deg[child]["flexion"])
        d = ik.coordinates[name] - imurig
        offset = placement_offset_deg(rig, ik.placed, child)
        assert np.ptp(imurig) > 5, child
        assert abs(np.median(d) - offset) < 1.0, (child, np.median(d), offset)
        assert np.max(np.abs(d - offset)) < 2.5, (child, np.max(np.abs(d - offset)))


def figure(result: dict, path: Path, window_s: tuple[float, float] = (36.0, 42.0)) -> None:
    """Per estimator: imurig's flexion, OpenSim's knee and the truth over ``window_s`` (s), then over the whole
    recording each one's error from the truth, and OpenSim − imurig."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(12, 7.5), gridspec_kw={"height_ratios": [3, 2, 1.5]})
    for col, (estimator, run) in enumerate(result["runs"].items()):
        t = run["t_s"]
        sel = (t >= window_s[0]) & (t <= window_s[1])
        ax = axes[0, col]
        ax.plot(t[sel], run["truth"][sel], color="0.6", lw=4, label="truth")
        ax.plot(t[sel], run["imurig"][sel], color="C0", lw=1.5, label="imurig export (shank_flexion_deg)")
        ax.plot(t[sel], run["opensim"][sel], color="C3", lw=1, ls="--", label="OpenSim IMU IK (shank_flexion)")
        ax.set_title(f"--estimator {estimator}", fontsize=10)
        ax.set_ylabel("knee flexion (°)")
        ax.legend(loc="upper right", fontsize=7)
        ax = axes[1, col]
        ax.plot(t, run["imurig"] - run["truth"], color="C0", lw=0.8,
                label=f"imurig − truth ({rms(run['imurig'] - run['truth']):.2f}° RMS)")
        ax.plot(t, run["opensim"] - run["truth"], color="C3", lw=0.6, ls="--",
                label=f"OpenSim − truth ({rms(run['opensim'] - run['truth']):.2f}° RMS)")
        ax.set_ylabel("error (°)")
        ax.legend(loc="lower left", fontsize=7)
        ax = axes[2, col]
        d = run["opensim"] - run["imurig"]
        ax.plot(t, d, color="C3", lw=0.6,
                label=f"OpenSim − imurig ({rms(d):.3f}° RMS, max {np.max(np.abs(d)):.3f}°)")
        ax.set_ylabel("(°)")
        ax.set_xlabel("time (s)")
        ax.legend(loc="lower left", fontsize=7)
    fig.suptitle("OpenSense (IMUPlacer + IMUInverseKinematicsTool) on imurig's .sto, the known hinge: "
                 "tests/test_opensim_ik.py", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)


if __name__ == "__main__":
    import tempfile
    import time

    start = time.perf_counter()
    result = run_hinge(Path(tempfile.mkdtemp(prefix="opensim_ik_")))
    print(f"recorded, exported and solved in {time.perf_counter() - start:.1f} s")
    for estimator, run in result["runs"].items():
        d = run["opensim"] - run["imurig"]
        e = run["imurig"] - run["truth"]
        print(f"{estimator}: {len(run['t_s'])} rows; OpenSim − imurig {rms(d):.4f}° RMS "
              f"(max {np.max(np.abs(d)):.4f}°), OpenSim − truth {rms(run['opensim'] - run['truth']):.3f}°, "
              f"imurig − truth {rms(e):.3f}° RMS (max {np.max(np.abs(e)):.2f}°)")
        for body, q in run["placed"].items():
            err = np.degrees(quat.angle_between_rad(q, result["rig"].body(body).q_body_sensor))
            print(f"  IMUPlacer's {body}_imu vs the rig's mount: {err:.3f}°")
        offset = placement_offset_deg(result["rig"], run["placed"], "shank")
        print(f"  OpenSim − imurig: median {np.median(d):.4f}°, the placements' offset {offset:.4f}°, "
              f"beyond it max {np.max(np.abs(d - offset)):.4f}°")
    figure(result, FIGURE)
    print(f"wrote {FIGURE}")
