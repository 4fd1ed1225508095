"""The short soak (12 s, 4 sensors at 1 kHz through ptys) as CI runs it: nothing lost, memory flat."""
from __future__ import annotations

import json
import subprocess
import sys

from conftest import ROOT


def test_short_soak_four_sensors_at_1khz_loses_nothing():
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "soak" / "soak.py"), "--minutes", "0.2", "--json"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    figures = json.loads(proc.stdout)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert figures["sensors"] == 4
    assert figures["sent"] >= 4 * 1000 * 11.9 and figures["received"] == figures["sent"] and figures["lost"] == 0
    assert figures["counter_breaks"] == 0 and figures["gaps"] == 0 and figures["queue_dropped"] == 0
    assert figures["rss_end_mb"] < figures["rss_start_mb"] + 20       # no per-sample growth
    assert 0 < figures["reader_cpu_pct_per_sensor"] < 50
    latency = figures["latency_ms"]          # device due time -> sample ready, over every read
    assert latency["reads"] > 4 * 12 * 100 and 0 <= latency["median"] <= latency["p99"] <= latency["max"]
