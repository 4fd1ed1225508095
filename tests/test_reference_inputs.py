"""References and sample files that used to give tracebacks or silently wrong scores: orientation CSVs with bad
cells, rows or times, marker CSVs with ragged rows, times in ms taken for s. Each copy is made from real bundled
data (a BROAD trial's reference orientations, the bundled recording's samples) and damaged in tmp_path."""
from __future__ import annotations

import io
import warnings

import numpy as np
import pytest

from conftest import BROAD, BUNDLED_LOG, run_cli
from imurig import quat
from imurig.errors import InputError
from imurig.rig.check.orientation_csv import read_orientation_csv, write_orientation_csv

TRIAL = BROAD / "07_undisturbed_fast_rotation_B.hdf5"


@pytest.fixture(scope="module")
def reference_lines(tmp_path_factory) -> list[str]:
    """The lines of an orientation CSV of a BROAD trial's own reference (opt_quat, its gaps as NaN rows)."""
    from imurig.drivers.broad import read_broad

    trial = read_broad(TRIAL)
    out = io.StringIO()
    write_orientation_csv(out, trial.t_s[:3000], trial.opt_quat[:3000])
    return out.getvalue().splitlines()


def _write(tmp_path, lines, name="ref.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _cell(lines, row, column, value):
    out = list(lines)
    fields = out[row].split(",")
    fields[column] = value
    out[row] = ",".join(fields)
    return out


def test_the_undamaged_copy_reads(tmp_path, reference_lines):
    t, q = read_orientation_csv(_write(tmp_path, reference_lines))
    assert len(t) == 3000 and np.all(np.diff(t) > 0)


@pytest.mark.parametrize("damage, message", [
    (lambda ls: _cell(ls, 101, 2, ""), r"ref.csv:102: column qx is empty"),
    (lambda ls: _cell(ls, 101, 0, ""), r"ref.csv:102: column t is empty"),
    (lambda ls: _cell(ls, 101, 3, "abc"), r"ref.csv:102: column qy: 'abc' is not a number"),
    (lambda ls: ls[:101] + [ls[101] + ",0.5"] + ls[102:], r"ref.csv:102: 6 fields, the header has 5"),
    (lambda ls: ls[:1], r"ref.csv: a header and no rows"),
    (lambda ls: ls[:1] + ls[:0:-1], r"ref.csv:3: column t: \S+ s is earlier than \S+ s on line 2"),
    (lambda ls: ls[:1000] + ls[1500:2000] + ls[1000:1500] + ls[2000:], r"ref.csv:1501: column t: .* is earlier"),
    (lambda ls: _cell(ls, 1200, 0, "9999"), r"ref.csv:1202: column t: .* is earlier than 9999 s"),
])
def test_damaged_orientation_csv_is_one_error(tmp_path, reference_lines, damage, message):
    path = _write(tmp_path, damage(reference_lines))
    with pytest.raises(InputError, match=message):
        read_orientation_csv(path)


def test_a_repeated_time_keeps_its_first_row(tmp_path, reference_lines):
    """``imurig integrate`` writes one row per input sample, a repeated sample time too: such a series reads back
    (as ``check --estimate`` reads it) with one row per time, the first (it was refused as unsorted)."""
    lines = list(reference_lines)
    for row in (101, 700, 2500):
        t = lines[row].split(",")[0]
        lines[row + 1] = ",".join([t, "1", "0", "0", "0"])         # same time, another orientation: not kept
    t, q = read_orientation_csv(_write(tmp_path, lines))
    full_t, full_q = read_orientation_csv(_write(tmp_path, reference_lines, name="full.csv"))
    assert len(t) == len(full_t) - 3 and np.all(np.diff(t) > 0)
    keep = np.ones(len(full_t), bool)
    keep[[101, 700, 2500]] = False                                  # the data rows given a repeated time
    assert np.array_equal(q, full_q[keep], equal_nan=True)


def test_an_unsorted_reference_is_not_scored(tmp_path, reference_lines):
    """``check`` scored a reference with a swapped block of rows (42° instead of 3.1°); now it refuses it."""
    lines = reference_lines[:1000] + reference_lines[1500:2000] + reference_lines[1000:1500] + reference_lines[2000:]
    ref = _write(tmp_path, lines)
    proc = run_cli("check", str(TRIAL), "--reference", str(ref), "-o", str(tmp_path / "out"), check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "ref.csv:1501: column t" in proc.stderr and "sort the rows by t" in proc.stderr


def test_reference_times_in_ms(tmp_path, reference_lines):
    lines = [reference_lines[0]] + [",".join([repr(float(r.split(",")[0]) * 1e3), *r.split(",")[1:]])
                                    for r in reference_lines[1:]]
    with pytest.raises(InputError, match=r"ref.csv: column t: the median time step is 3.5 s .*milliseconds"):
        read_orientation_csv(_write(tmp_path, lines))


@pytest.fixture(scope="module")
def samples_lines(tmp_path_factory) -> list[str]:
    """The first 3000 rows of the bundled recording as a samples CSV (``imurig decode``)."""
    out = tmp_path_factory.mktemp("samples") / "s.csv"
    run_cli("decode", str(BUNDLED_LOG), "-o", str(out))
    return out.read_text().splitlines()[:3001]


def test_samples_times_in_ms(tmp_path, samples_lines):
    """A samples CSV in ms was integrated as if the sensor ran at 0.29 Hz; now integrate and check refuse it, and
    read it as ms when its column says so (the reader itself keeps any times: a written file reads back)."""
    from imurig.drivers.samples_csv import read_samples_csv

    ms = [samples_lines[0]] + [",".join([repr(float(r.split(",")[0]) * 1e3), *r.split(",")[1:]])
                               for r in samples_lines[1:]]
    path = _write(tmp_path, ms, "s_ms.csv")
    proc = run_cli("integrate", str(path), "-o", str(tmp_path / "o.csv"), check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "s_ms.csv: column t: the median time step is 3.5 s (0.286 Hz)" in proc.stderr
    assert "milliseconds" in proc.stderr and not (tmp_path / "o.csv").exists()
    proc = run_cli("check", str(path), "--reference", str(BUNDLED_LOG.with_name("broad07_markers.c3d")),
                   "-o", str(tmp_path / "out"), check=False)
    assert proc.returncode == 1 and "s_ms.csv: column t: the median time step is 3.5 s" in proc.stderr
    named = _write(tmp_path, ["t_ms" + ms[0][1:]] + ms[1:], "named.csv")
    block = read_samples_csv(named)
    assert np.allclose(block.t_s, [float(r.split(",")[0]) for r in samples_lines[1:]])
    assert any("t_ms read as milliseconds" in n for n in block.notes)


def test_marker_csv_ragged_row_and_ms(tmp_path):
    from imurig.rig.check.markers import read_c3d, read_markers

    data = read_c3d(BUNDLED_LOG.with_name("broad07_markers.c3d"))
    names = data.names[:3]
    rows = ["t," + ",".join(f"{n}_{a}" for n in names for a in "xyz")]
    for k in range(500):
        rows.append(",".join([repr(float(data.t_s[k]))]
                             + ["" if not np.isfinite(v) else repr(float(v)) for v in data.positions_m[k, :3].ravel()]))
    assert read_markers(_write(tmp_path, rows, "m.csv")).positions_m.shape == (500, 3, 3)
    ragged = rows[:40] + [rows[40] + ",1.0"] + rows[41:]
    with pytest.raises(InputError, match=r"m.csv:41: 11 fields, the header has 10"):
        read_markers(_write(tmp_path, ragged, "m.csv"))
    text = _cell(rows, 40, 4, "x1")
    with pytest.raises(InputError, match=rf"m.csv:41: column {names[1]}_x: 'x1' is not a number"):
        read_markers(_write(tmp_path, text, "m.csv"))
    ms = [rows[0]] + [",".join([repr(float(r.split(",")[0]) * 1e3), *r.split(",")[1:]]) for r in rows[1:]]
    with pytest.raises(InputError, match=r"m.csv: column t: .*milliseconds"):
        read_markers(_write(tmp_path, ms, "m.csv"))


def test_q0_example_is_a_unit_quaternion(tmp_path, samples_lines):
    path = _write(tmp_path, samples_lines, "s.csv")
    proc = run_cli("integrate", str(path), "--q0", "1,2", check=False)
    assert proc.returncode == 1
    assert "e.g. 1,0,0,0" in proc.stderr and "0,0,0,0" not in proc.stderr


def test_zero_quaternions_give_nan_without_numpy_warnings(tmp_path, reference_lines):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        q = quat.normalize(np.array([[0.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0]]))
        assert np.isnan(q[0]).all() and np.allclose(q[1], quat.IDENTITY)
        assert np.isnan(quat.from_axis_angle(np.zeros(3), 1.0)).all()
    # a reference whose quaternion is zero in some rows: those rows are gaps, and check says nothing of numpy
    lines = list(reference_lines)
    for k in range(200, 260):
        lines[k] = ",".join([lines[k].split(",")[0], "0", "0", "0", "0"])
    ref = _write(tmp_path, lines)
    proc = run_cli("check", str(TRIAL), "--reference", str(ref), "-o", str(tmp_path / "out"), check=False)
    assert "RuntimeWarning" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("value", ["1e300", "-4e3"])
def test_one_impossible_gyro_value_is_a_gap_not_nan_forever(tmp_path, samples_lines, value):
    """One gyro value of 1e300 made every later orientation NaN with exit 0; now that sample is dropped, reported
    with its time, and the step over it is a gap: the rest of the run matches the undamaged one."""
    good = _write(tmp_path, samples_lines, "good.csv")
    bad = _write(tmp_path, _cell(samples_lines, 1501, 2, value), "bad.csv")
    run_cli("integrate", str(good), "-o", str(tmp_path / "good_q.csv"))
    proc = run_cli("integrate", str(bad), "-o", str(tmp_path / "bad_q.csv"))
    t_bad = float(samples_lines[1501].split(",")[0])
    warning = next(line for line in proc.stderr.splitlines() if "warning" in line)
    assert "bad.csv: 1 invalid sample(s) dropped" in warning and f"{t_bad:.4f} s" in warning and "gap" in warning
    _, q_good = read_orientation_csv(tmp_path / "good_q.csv")
    _, q_bad = read_orientation_csv(tmp_path / "bad_q.csv")
    nan_rows = np.flatnonzero(np.isnan(q_bad).any(axis=1))
    assert nan_rows.tolist() == [1500]
    after = np.degrees(quat.angle_between_rad(q_good[1501:], q_bad[1501:]))
    assert after.max() < 1.0, after.max()    # one step held over a 7 ms gap, not a poisoned integral


def test_streaming_integrator_holds_over_an_impossible_rate(samples_lines):
    from imurig.rig.estimate.integrate import StreamingIntegrator

    table = np.array([[float(x) for x in r.split(",")[:4]] for r in samples_lines[1:]])
    t, w = table[:, 0], table[:, 1:4]
    bad = w.copy()
    bad[1500, 0] = 1e300
    good_q = StreamingIntegrator("causal4").update_block(t, w).copy()
    s = StreamingIntegrator("causal4")
    q = s.update_block(t, bad)
    assert s.dropped == 1 and np.isfinite(q[1501:]).all()
    assert np.degrees(quat.angle_between_rad(good_q[1501:], q[1501:])).max() < 1.0


def test_damaged_rig_reference_table(tmp_path, reference_lines):
    """The rig check's reference CSV (t,NAME_qw..NAME_qz): the same damage is one line naming line and column."""
    from imurig.rig.check.reference import read_orientation_table

    lines = ["t,ARM_qw,ARM_qx,ARM_qy,ARM_qz"] + reference_lines[1:]
    t, table = read_orientation_table(_write(tmp_path, lines, "table.csv"))
    assert len(t) == 3000 and set(table) == {"ARM"}
    for damaged, message in [
            (_cell(lines, 101, 3, "abc"), r"table.csv:102: column ARM_qy: 'abc' is not a number"),
            (lines[:101] + [lines[101] + ",0.5"] + lines[102:], r"table.csv:102: 6 fields, the header has 5"),
            (lines[:1000] + lines[1500:2000] + lines[1000:1500] + lines[2000:], r"table.csv:1501: column t: .* not "
                                                                                  r"later"),
            (lines[:1], r"table.csv: a header and no rows")]:
        with pytest.raises(InputError, match=message):
            read_orientation_table(_write(tmp_path, damaged, "table.csv"))
