"""Marker readers (C3D via ezc3d, TRC, CSV) and marker-cluster technical frames."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from _check_helpers import GEOMETRY_M, MARKER_NAMES, make_synthetic, write_c3d
from imurig import quat
from imurig.errors import InputError
from imurig.rig.check.markers import read_markers
from imurig.rig.check.technical_frames import cluster_geometry, fit_cluster, three_marker_frame


@pytest.fixture(scope="module")
def synthetic():
    return make_synthetic(t0_s=40.0, t1_s=50.0)


def _write_trc(path, t, pos_mm, names):
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             f"100\t100\t{len(t)}\t{len(names)}\tmm\t100\t1\t{len(t)}",
             "Frame#\tTime\t" + "\t\t\t".join(names),
             "\t\t" + "\t".join(f"{a}{i + 1}" for i in range(len(names)) for a in "XYZ"), ""]
    for k, tk in enumerate(t):
        vals = ["" if not np.isfinite(v) else f"{v:.6f}" for v in pos_mm[k].ravel()]
        lines.append(f"{k + 1}\t{tk:.6f}\t" + "\t".join(vals))
    path.write_text("\n".join(lines) + "\n")


def test_c3d_trc_and_csv_read_the_same_markers(tmp_path, synthetic):
    t, pos = synthetic.t_ref_s[:300], synthetic.positions_m[:300]
    write_c3d(tmp_path / "m.c3d", t, pos)
    _write_trc(tmp_path / "m.trc", t, pos * 1e3, MARKER_NAMES)
    header = "t," + ",".join(f"{n}_{a}" for n in MARKER_NAMES for a in "xyz")
    table = np.column_stack([t, (pos * 1e3).reshape(len(t), -1)])
    with open(tmp_path / "m.csv", "w") as f:
        f.write(header + "\n")
        for row in table:
            f.write(",".join("" if not np.isfinite(v) else repr(float(v)) for v in row) + "\n")
    for name, unit, atol in (("m.c3d", None, 1e-6), ("m.trc", None, 1e-9), ("m.csv", "mm", 1e-12)):
        m = read_markers(tmp_path / name, unit)
        assert m.names == MARKER_NAMES
        np.testing.assert_allclose(m.t_s, t, atol=1e-5)
        np.testing.assert_array_equal(np.isnan(m.positions_m), np.isnan(pos))
        ok = np.isfinite(pos)
        np.testing.assert_allclose(m.positions_m[ok], pos[ok], atol=atol)
    # The same CSV read as metres is 1000 times larger: the unit is applied, not guessed.
    m = read_markers(tmp_path / "m.csv")
    np.testing.assert_allclose(np.nanmax(np.abs(m.positions_m)), 1e3 * np.nanmax(np.abs(pos)))


def test_select_names_missing_and_available(tmp_path, synthetic):
    write_c3d(tmp_path / "m.c3d", synthetic.t_ref_s[:50], synthetic.positions_m[:50])
    m = read_markers(tmp_path / "m.c3d")
    assert m.select(["M3", "M1", "M2"]).names == ("M3", "M1", "M2")
    with pytest.raises(InputError) as exc:
        m.select(["M1", "HEEL", "M2"])
    assert "HEEL" in str(exc.value) and "M1, M2, M3, M4, M5" in str(exc.value)


def test_wrong_kind_of_marker_file(tmp_path):
    (tmp_path / "x.trc").write_text("hello\n")
    with pytest.raises(InputError, match="not a TRC file"):
        read_markers(tmp_path / "x.trc")
    (tmp_path / "x.c3d").write_bytes(b"\x00" * 100)
    with pytest.raises(InputError, match="C3D"):
        read_markers(tmp_path / "x.c3d")


def test_three_marker_frame_is_the_lecture_construction():
    r_true = Rotation.random(50, random_state=3)
    origin = np.random.default_rng(3).normal(size=(50, 3))
    p = origin[:, None] + np.einsum("nij,mj->nmi", r_true.as_matrix(), GEOMETRY_M[:3])
    r = three_marker_frame(p[:, 0], p[:, 1], p[:, 2])
    np.testing.assert_allclose(r, r_true.as_matrix(), atol=1e-12)
    i = (p[:, 1] - p[:, 0]) / np.linalg.norm(p[:, 1] - p[:, 0], axis=1, keepdims=True)
    np.testing.assert_allclose(r[:, :, 0], i, atol=1e-12)


def test_kabsch_fit_with_noise_dropouts_and_gaps(synthetic):
    s = synthetic
    fit = fit_cluster(s.positions_m)
    q_true = quat.multiply(quat.multiply(s.q_omc_enu, s.q_enu_sensor), quat.conjugate(s.q_cluster_sensor))
    # The geometry from the data is the true one to well under the marker noise (median over frames).
    np.testing.assert_allclose(fit.geometry_m, GEOMETRY_M, atol=2e-4)
    visible = np.isfinite(s.positions_m).all(axis=2).sum(axis=1)
    np.testing.assert_array_equal(fit.valid, (visible >= 3) & np.isfinite(q_true).all(axis=1))
    err_deg = np.degrees(quat.angle_between_rad(fit.q_lab_cluster[fit.valid], q_true[fit.valid]))
    # 0.5 mm on markers ~7 cm from the centroid: ~0.25° per axis, so ~0.4° typical, ~0.8° at the 95th percentile.
    assert np.percentile(err_deg, 95) < 1.0 and np.median(err_deg) < 0.5
    # Residual RMS distance: 0.5 mm per axis is 0.87 mm in 3-D, times √(9/15) for the 6 fitted parameters of
    # 15 coordinates: ~0.67 mm.
    assert 0.55e-3 < np.nanmedian(fit.residual_rms_m) < 0.8e-3
    # Against an independent per-frame fit (scipy align_vectors) on the visible markers.
    for k in np.flatnonzero(fit.valid)[::97]:
        vis = np.isfinite(s.positions_m[k]).all(axis=1)
        a = s.positions_m[k, vis] - s.positions_m[k, vis].mean(axis=0)
        b = fit.geometry_m[vis] - fit.geometry_m[vis].mean(axis=0)
        r, _ = Rotation.align_vectors(a, b)
        assert np.degrees(quat.angle_between_rad(r.as_quat(scalar_first=True), fit.q_lab_cluster[k])) < 1e-6


def test_exactly_three_markers_and_too_few():
    r_true = Rotation.random(20, random_state=4)
    p = np.einsum("nij,mj->nmi", r_true.as_matrix(), GEOMETRY_M[:3])
    p[5, 2] = np.nan
    fit = fit_cluster(p)
    assert not fit.valid[5] and fit.valid.sum() == 19
    np.testing.assert_allclose(np.abs(np.sum(fit.q_lab_cluster[fit.valid] * r_true.as_quat(scalar_first=True)[fit.valid], axis=1)), 1.0, atol=1e-12)
    with pytest.raises(InputError, match="at least 3 markers"):
        fit_cluster(p[:, :2])
    with pytest.raises(InputError, match="no frame has all"):
        cluster_geometry(np.full((10, 4, 3), np.nan))
