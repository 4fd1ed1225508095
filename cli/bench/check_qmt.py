"""The accuracy check against its peer, qmt (Laidig & Seel's toolbox, whose sync and alignment made BROAD).

Known-truth cases made from real data: a bundled BROAD trial's gyro, accelerometer and magnetometer, recorded on an
IMU clock that is ``shift_s`` behind the lab's and over a longer window than the markers; five markers carried by
the trial's optical orientation through a secret sensor-to-cluster mount ``q_cluster_sensor`` and a lab frame turned
from ENU, with 0.5 mm noise and 3 % dropouts. Both tools start from the same two files (an IMU samples CSV, a marker
CSV) inside the timer:

- imurig: :func:`imurig.rig.check.sensor_check.check_one` with :class:`~imurig.rig.check.sensor_check.CheckParams` (gyro
  estimator only), the whole check: read, technical frames, time offset, mount, estimate, score.
- qmt: ``qmt.syncOptImu`` (offset and clock rate from the gyro norms) and ``qmt.alignOptImu`` (sensor-to-segment
  and lab-to-earth rotations from gyro and accelerometer) on the IMU data mapped onto the marker samples, both with
  ``fast=True`` (one start each instead of 49 and 24: the same answer here at ~40× less time). qmt has no marker
  step: its input orientation and position are the cluster's, from imurig's marker fit (``load_reference``), and that
  fit is inside qmt's timer too.

Figures per case and tool: ``clock_error_ms`` (found offset − applied shift; BROAD's own synchronisation was made
with qmt's method, so its answer on these trials is not independent, and the gyro's own filter delay, 4.2–4.6 ms by
norm correlation, is in imurig's), ``rotation_error_deg`` (found mount against the secret one) and ``wall_s``.

Run ``python -m imurig.cli.bench.check_qmt [--quick]`` for a table.
"""
from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imurig import quat
from imurig.cli.bench._data import bundled_file

CLUSTER_M = np.array([[0.0, 0.0, 0.0], [0.11, 0.0, 0.0], [0.02, 0.085, 0.0], [0.06, 0.035, 0.055],
                      [0.095, 0.075, 0.015]])    # five markers, the first three not collinear
MARKER_NOISE_M = 5e-4
DROPOUT = 0.03
#: trial, when the markers start (s, trial clock, in the movement), IMU clock shift (s), secret mount (rotation
#: vector, degrees), lab heading from ENU (degrees), seed
CASES = (("07_undisturbed_fast_rotation_B", 50.0, 0.8373, (20.0, -35.0, 50.0), 70.0, 6),
         ("02_undisturbed_slow_rotation_B", 50.0, -1.2191, (-60.0, 10.0, 25.0), -30.0, 7),
         ("24_disturbed_tapping_A", 50.0, 0.3109, (5.0, 80.0, -15.0), 160.0, 8),
         ("10_undisturbed_slow_translation_A", 50.0, -0.4517, (35.0, 15.0, -70.0), 100.0, 9),
         ("33_disturbed_attached_magnet_2cm", 50.0, 1.0821, (-10.0, -45.0, 30.0), -120.0, 10))
#: timed rounds per case (the figures found are the same every round; the times are each tool's worst)
ROUNDS = 3
MARKER_S = 50.0          # marker capture length; the IMU records 5 s more on each side


@dataclass(frozen=True)
class Case:
    """One known-truth case written to ``imu_csv`` and ``markers_csv``: the applied ``shift_s`` (time to add to the
    IMU clock to get the lab's) and the secret ``q_cluster_sensor``."""

    name: str
    imu_csv: Path
    markers_csv: Path
    shift_s: float
    q_cluster_sensor: np.ndarray


def make_case(folder: Path, trial: str, t_start_s: float, shift_s: float, mount_deg, lab_heading_deg: float,
              seed: int) -> Case:
    """Write one case's files into ``folder`` (see the module docstring)."""
    from imurig.drivers.broad import read_broad

    tr = read_broad(bundled_file(f"replay_logs/broad/{trial}.hdf5"))
    q_cluster_sensor = quat.from_rotvec(np.radians(mount_deg))
    q_lab_enu = quat.from_rotvec([0.0, 0.0, np.radians(lab_heading_deg)])
    rng = np.random.default_rng(seed)
    on = (tr.t_s >= t_start_s) & (tr.t_s < t_start_s + MARKER_S)
    q_lab_cluster = quat.multiply(quat.multiply(q_lab_enu, tr.opt_quat[on]), quat.conjugate(q_cluster_sensor))
    origin = quat.rotate(q_lab_enu, tr.opt_pos[on]) + np.array([0.5, -1.0, 0.9])
    n = int(on.sum())
    markers = origin[:, None, :] + quat.rotate(q_lab_cluster[:, None, :], np.broadcast_to(CLUSTER_M, (n, 5, 3)))
    markers = markers + rng.normal(0.0, MARKER_NOISE_M, markers.shape)
    markers[rng.random((n, 5)) < DROPOUT] = np.nan
    names = [f"C{i + 1}" for i in range(len(CLUSTER_M))]
    header = "t," + ",".join(f"{m}_{a}" for m in names for a in "xyz")
    markers_csv = folder / f"{trial[:2]}_markers.csv"
    np.savetxt(markers_csv, np.column_stack([tr.t_s[on], markers.reshape(n, -1)]), delimiter=",", header=header,
               comments="", fmt="%.9g")
    rec = (tr.t_s >= t_start_s - 5.0) & (tr.t_s < t_start_s + MARKER_S + 5.0)
    b = tr.block
    imu_csv = folder / f"{trial[:2]}_imu.csv"
    np.savetxt(imu_csv, np.column_stack([tr.t_s[rec] - shift_s, b.gyro_rad_s[rec], b.accel_m_s2[rec], b.mag[rec]]),
               delimiter=",", header="t,gx,gy,gz,ax,ay,az,mx,my,mz", comments="", fmt="%.17g")
    return Case(trial, imu_csv, markers_csv, shift_s, q_cluster_sensor)


def run_imurig(case: Case) -> tuple[float, np.ndarray]:
    """``(time offset s, q_cluster_sensor)`` found by ``imurig check`` (library form)."""
    from imurig.rig.check.sensor_check import CheckParams, check_one

    m = check_one(case.imu_csv, case.markers_csv, CheckParams(estimators=("gyro",))).metrics
    return float(m["time_offset_s"]), np.asarray(m["q_cluster_sensor"], dtype=np.float64)


def run_qmt(case: Case) -> tuple[float, np.ndarray]:
    """``(time offset s, q_cluster_sensor)`` found by qmt's ``syncOptImu`` + ``alignOptImu`` (module docstring)."""
    import qmt

    from imurig.rig.check.markers import read_markers
    from imurig.rig.check.reference import load_reference

    imu = np.loadtxt(case.imu_csv, delimiter=",", skiprows=1)
    t_imu, gyr, acc, mag = imu[:, 0], imu[:, 1:4], imu[:, 4:7], imu[:, 7:10]
    ref = load_reference(case.markers_csv)
    with np.errstate(invalid="ignore"):
        pos = np.nanmean(read_markers(case.markers_csv).positions_m, axis=1)
    imu_rate = 1.0 / float(np.median(np.diff(t_imu)))
    opt_rate = 1.0 / float(np.median(np.diff(ref.t_s)))
    sync = qmt.syncOptImu(ref.q_lab_body, opt_rate, gyr, imu_rate, params=dict(fast=True))
    ind = qmt.SyncMapper(sync).map("opt", "ind", np.arange(len(ref.t_s)), "imu", "ind")
    on_opt = [qmt.vecInterp(x, ind) for x in (gyr, acc, mag)]
    alignment = qmt.alignOptImu(*on_opt, ref.q_lab_body, pos, opt_rate, params=dict(fast=True))
    # opt sample 0 is IMU sample ind[0], i.e. IMU time t_imu[0] + ind[0] / rate: the lab time is that plus the offset
    offset_s = float(ref.t_s[0] - (t_imu[0] + ind[0] / imu_rate))
    return offset_s, np.asarray(alignment["qImu2Seg"], dtype=np.float64)


def _score(case: Case, found: tuple[float, np.ndarray], wall_s: float) -> dict:
    offset_s, q = found
    return {"clock_error_ms": round((offset_s - case.shift_s) * 1e3, 3),
            "rotation_error_deg": round(float(np.degrees(quat.angle_between_rad(q, case.q_cluster_sensor))), 4),
            "wall_s": round(wall_s, 3)}


def run(quick: bool = False) -> dict:
    """``check_vs_qmt``: per tool the median over the cases (every bundled BROAD trial; ``quick``: the first) of
    ``clock_error_ms`` (absolute), ``rotation_error_deg`` and ``wall_s`` (each case's worst of :data:`ROUNDS` rounds,
    the tools' order alternating round by round); the cases one by one under ``check_vs_qmt_cases``. Without qmt
    installed, imurig's figures only and a note."""
    try:
        import qmt  # noqa: F401
        have_qmt = True
    except ImportError:
        have_qmt = False
    tools = {"imurig": run_imurig, **({"qmt": run_qmt} if have_qmt else {})}
    cases_out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for spec in CASES[:1] if quick else CASES:
            case = make_case(Path(tmp), *spec)
            row = {"shift_s": case.shift_s, "mount_deg": float(np.degrees(quat.angle_between_rad(
                quat.IDENTITY, case.q_cluster_sensor)))}
            order = list(tools)
            walls: dict[str, list[float]] = {name: [] for name in tools}
            for k in range(1 if quick else ROUNDS):   # in turn, case by case, first tool alternating: load falls on
                for name in (order if k % 2 == 0 else order[::-1]):                       # both alike
                    t0 = time.perf_counter()
                    found = tools[name](case)
                    walls[name].append(time.perf_counter() - t0)
                    row[name] = _score(case, found, max(walls[name]))
                    row[name]["wall_s_runs"] = [round(w, 3) for w in walls[name]]
            cases_out[case.name] = row

    def median(tool: str, key: str) -> float:
        return round(float(np.median([abs(r[tool][key]) for r in cases_out.values()])), 4)

    summary = {tool: {key: median(tool, key) for key in ("clock_error_ms", "rotation_error_deg", "wall_s")}
               for tool in tools}
    out = {"check_vs_qmt": summary, "check_vs_qmt_cases": cases_out,
           "check_vs_qmt_scope": "real BROAD gyro/acc/mag on a shifted IMU clock, 5 noisy markers (0.5 mm, 3 % "
                                 "dropouts) through a secret mount; both from the same two CSV files inside the "
                                 "timer; qmt with fast=True; median over the cases of |error|; "
                                 + (f"the first of {len(CASES)} trials, one round" if quick else
                                    f"every bundled BROAD trial ({len(CASES)}), wall time the worst of {ROUNDS} "
                                    f"rounds with the order alternating")}
    if not have_qmt:
        out["check_vs_qmt_note"] = "qmt not installed (pip install qmt): imurig only"
    return out


def _table(r: dict) -> str:
    lines = ["accuracy check vs qmt (" + r["check_vs_qmt_scope"] + ")",
             f"{'case':34s} {'tool':7s} {'clock error ms':>15s} {'mount error °':>14s} {'wall s':>8s}"]
    for name, row in r["check_vs_qmt_cases"].items():
        for tool in ("imurig", "qmt"):
            if tool in row:
                f = row[tool]
                lines.append(f"{name:34s} {tool:7s} {f['clock_error_ms']:15.3f} {f['rotation_error_deg']:14.4f} "
                             f"{f['wall_s']:8.2f}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(_table(run(quick="--quick" in sys.argv)))
