"""The benchmarks measure what they say (no timing is asserted here: the figures are printed by ``imurig bench``).

The known-truth cases of the qmt comparison really hold the shift and mount they claim, the real-data accuracy table
is BROAD's, the external decoders agree with ours on the same bytes, the pipeline's loss counter sees a lost sample,
and the README section is regenerated from a saved run.
"""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from imurig import quat


def test_accuracy_table_is_broads_and_says_what_the_4th_order_scheme_gains_on_real_data():
    from imurig.cli.bench import accuracy

    r = accuracy.run(quick=True)
    table = r["broad_rmse_deg"]
    assert sorted(table) == ["02", "07", "10", "24", "33"]
    for short, row in table.items():
        assert set(row) >= {"zoh", "causal4", "centred4"}
        assert all(0.3 < v < 15 for v in row.values()), row       # degrees: a frame slip would be tens
        # the lead is real but small on real data (bias and noise dominate): what the README must say
        assert 0.99 < r["centred4_lead_over_zoh"][short] < 1.5
        if "vqf" in row:
            assert row["vqf"] < row["centred4"]                     # a 9D filter beats drifting gyro-only
    # the same figures test_broad_integration pins, independently computed there
    assert table["07"]["centred4"] == pytest.approx(3.71, abs=0.5)


def test_qmt_cases_hold_the_shift_and_mount_they_claim(tmp_path):
    """imurig's check (an independent path: marker CSV → frames → sync → Wahba) recovers the case's secret, and so
    does qmt where it is installed: the case is what the comparison says it is."""
    from imurig.cli.bench import check_qmt

    case = check_qmt.make_case(tmp_path, *check_qmt.CASES[0])
    assert case.imu_csv.read_text().startswith("t,gx,gy,gz,ax,ay,az,mx,my,mz")
    offset, q = check_qmt.run_imurig(case)
    assert abs(offset - case.shift_s) < 0.01                      # within the gyro's few-ms filter delay
    assert np.degrees(quat.angle_between_rad(q, case.q_cluster_sensor)) < 1.0
    assert np.degrees(quat.angle_between_rad(quat.IDENTITY, case.q_cluster_sensor)) > 30   # a real secret
    pytest.importorskip("qmt", reason="qmt (the bench extra) not installed")
    offset_qmt, q_qmt = check_qmt.run_qmt(case)
    assert abs(offset_qmt - case.shift_s) < 0.01
    assert np.degrees(quat.angle_between_rad(q_qmt, case.q_cluster_sensor)) < 1.0


def test_the_x_imu3_decoder_agrees_with_x_ios_parser_on_the_bench_streams():
    pytest.importorskip("ximu3", reason="ximu3 (the bench extra) not installed")
    from imurig.cli.bench.decode import external

    out = external(quick=True)
    for protocol in ("ximu3", "ximu3-ascii"):
        f = out[protocol]
        assert f["agree"] and f["imurig_decoded"] == f["ximu3_decoded"] == f["messages"], f


def test_the_recording_reader_agrees_with_the_official_mcap_reader():
    from imurig.cli.bench.recording import BUNDLED_LOG, agrees_with_mcap_reader

    out = agrees_with_mcap_reader(BUNDLED_LOG)
    assert out["agree"] and out["messages_ours"] == out["messages_mcap"] > 10_000


class _FakeSource:
    def __init__(self, batches):
        self.batches = list(batches)
        self.status = "fine"

    def drain(self):
        return self.batches.pop(0) if self.batches else []


def test_pipeline_counter_sees_wraps_as_consecutive_and_a_skip_as_a_break():
    from imurig.cli.bench.pipeline import _Counted

    def samples(counters):
        return [SimpleNamespace(counter=c) for c in counters]

    c = _Counted(_FakeSource([samples([65533, 65534, 65535]), samples([0, 1]), [], samples([3, 4])]))
    for _ in range(4):
        c.drain()
    assert c.received == 7 and c.breaks == 1          # 1 -> 3: one frame lost
    assert c.newest_count == 7                         # samples since the first, the lost one counted as sent
    assert c.status == "fine"                          # everything else is the real source's


def test_markdown_is_regenerated_from_a_saved_run(cli, tmp_path):
    from imurig.cli.bench import accuracy
    from imurig.cli.bench.machine import machine

    run = {"machine": machine(), "quick": False, "parts": {"accuracy": {"elapsed_s": 1.0}}, "errors": {},
           "kernels": "numba", **accuracy.run(quick=True),
           "streaming_us_per_sample": {"imurig_causal4": {"median_us": 0.5}, "vqf": {"median_us": 0.6},
                                       "imurig_speedup_per_round": {"vqf": 1.2}}}
    saved = tmp_path / "run.json"
    saved.write_text(json.dumps(run))
    md = cli("bench", "--from", str(saved), "--markdown").stdout
    assert "### Accuracy on real data (BROAD)" in md and "| 07 undisturbed fast rotation B |" in md
    assert "numpy rows inside the timer" in md and "1.20×" in md
    assert "integrator kernels: numba" in md
    bad = tmp_path / "bad.json"
    for text in ("{}", "[1, 2]", '{"machine": {}, "errors": {}}'):      # not a run, not a mapping, no machine facts
        bad.write_text(text)
        proc = cli("bench", "--from", str(bad), check=False)
        assert proc.returncode == 1 and "not a saved `imurig bench --json` run" in proc.stderr, (text, proc.stderr)
        assert "Traceback" not in proc.stderr
