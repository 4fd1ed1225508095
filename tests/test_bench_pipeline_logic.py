"""The capacity bench's own logic on synthetic timelines: when a view stalls, when a sample is lost, how three runs
make a median and a worst, and how a capacity is read from the loads (``cli/bench/pipeline.py``); and the
generated README section, which names every run."""
from __future__ import annotations

import numpy as np

from imurig.cli.bench.markdown import pipeline_section
from imurig.cli.bench.pipeline import (
    MAX_FRAME_INTERVAL_S,
    MIN_FPS,
    capacity,
    frame_verdict,
    live_view_options,
    loss_verdict,
    summarise_runs,
)


def _frames(fps: float, seconds: float = 8.0, stall_at_s: float | None = None, stall_s: float = 0.0) -> np.ndarray:
    """Frame end times (s) at ``fps`` with jitter, and one stall of ``stall_s`` at ``stall_at_s``."""
    rng = np.random.default_rng(7)
    steps = np.full(int(seconds * fps), 1.0 / fps) * rng.uniform(0.9, 1.1, int(seconds * fps))
    t = np.cumsum(steps)
    if stall_at_s is not None:
        t[t > stall_at_s] += stall_s
    return t


def test_a_steady_view_passes_and_one_at_29_fps_does_not():
    ok = frame_verdict(_frames(45.0), 1.0, 8.0)
    assert ok["stall_free"] and 43 < ok["fps_median"] < 47 and ok["frame_interval_ms"]["max"] < 30
    slow = frame_verdict(_frames(29.0), 1.0, 8.0)
    assert not slow["stall_free"] and slow["fps_median"] < MIN_FPS
    assert frame_verdict(_frames(31.0), 1.0, 8.0)["stall_free"]


def test_one_long_frame_is_a_stall_even_at_a_good_median():
    stalled = frame_verdict(_frames(60.0, stall_at_s=4.0, stall_s=0.15), 1.0, 8.0)
    assert stalled["fps_median"] > 55 and not stalled["stall_free"]
    assert stalled["frame_interval_ms"]["max"] > MAX_FRAME_INTERVAL_S * 1e3
    # the same stall inside the first (settling) second does not count
    assert frame_verdict(_frames(60.0, stall_at_s=0.5, stall_s=0.15), 1.0, 8.0)["stall_free"]


def test_too_few_frames_is_no_pass():
    assert not frame_verdict([2.0], 1.0, 8.0)["stall_free"]
    assert frame_verdict([], 1.0, 8.0)["fps_median"] == 0.0


def test_any_loss_fails():
    assert loss_verdict(8000, 8000)
    assert not loss_verdict(8000, 7999)                                  # a sample did not arrive
    assert not loss_verdict(8000, 8000, queue_dropped=1)
    assert not loss_verdict(8000, 8000, checksum_errors=1)
    assert not loss_verdict(8000, 8000, overrun_bytes=47)
    assert not loss_verdict(8000, 8000, counter_breaks=1)                 # all arrived, one out of order


def _run(fps: float, ok: bool, cpu: float = 50.0) -> dict:
    return {"fps_median": fps, "ok": ok, "cpu_us_per_sample": cpu, "frame_interval_ms": {"max": 40.0}}


def test_three_runs_give_every_run_the_median_and_the_worst():
    runs = [_run(41.0, True), _run(28.0, False), _run(35.0, True)]
    s = summarise_runs(runs)
    assert s["runs"] == runs and s["median"]["fps_median"] == 35.0 and s["worst"]["fps_median"] == 28.0
    assert s["ok_median_run"] and not s["ok_every_run"]
    # a run that failed by a loss at a high frame rate is the worst one
    lossy = summarise_runs([_run(50.0, True), _run(55.0, False), _run(45.0, True)])
    assert lossy["worst"]["fps_median"] == 55.0 and lossy["median"]["fps_median"] == 50.0
    assert not lossy["ok_every_run"] and lossy["ok_median_run"]


def test_capacity_is_the_last_load_passed_with_every_lighter_one():
    def summary(every, median):
        return {"ok_every_run": every, "ok_median_run": median}

    loads = {"1": summary(True, True), "2": summary(True, True), "4": summary(False, True),
             "8": summary(True, True), "12": summary(False, False)}
    assert capacity(loads, "ok_every_run") == 2              # 8 passed, but 4 did not
    assert capacity(loads, "ok_median_run") == 8
    assert capacity({"1": summary(False, False)}, "ok_every_run") == 0


def test_the_default_view_is_the_one_live_opens():
    from imurig.viz.view import DEFAULT_TRAIL_S

    default, lean = live_view_options(False, "t"), live_view_options(True, "t")
    assert default.trail_s == DEFAULT_TRAIL_S and not default.lean
    assert lean.lean and lean.trail_s == DEFAULT_TRAIL_S


def test_the_readme_section_names_every_run_and_the_headline_is_every_run():
    def load(n, fps_list, oks):
        runs = [dict(_run(f, ok), sensors=n) for f, ok in zip(fps_list, oks)]
        return summarise_runs(runs)

    default = {"1": load(1, [60.1, 58.0, 59.0], [True] * 3), "8": load(8, [31.0, 29.5, 33.0], [True, False, True])}
    lean = {"1": load(1, [90.0, 91.0, 92.0], [True] * 3), "8": load(8, [40.0, 41.0, 39.0], [True] * 3)}
    r = {"sensors_1khz_no_loss": capacity(default, "ok_every_run"), "pipeline_scope": "scope",
         "pipeline_runs_per_load": 3,
         "pipeline_views": {"default": {"sensors_1khz_every_run": capacity(default, "ok_every_run"),
                                        "sensors_1khz_median_run": capacity(default, "ok_median_run"),
                                        "loads": default},
                            "lean": {"sensors_1khz_every_run": capacity(lean, "ok_every_run"),
                                     "sensors_1khz_median_run": capacity(lean, "ok_median_run"), "loads": lean}}}
    text = "\n".join(pipeline_section(r))
    assert "kept **1** sensors" in text and "(8 in the median run)" in text
    assert "with `--lean`, 8 in every run and 8 in the median run" in text
    assert "| default | 8 | no | yes | 31.0, 29.5, 33.0 |" in text


def test_a_run_saved_before_the_three_run_set_still_renders():
    import json

    from conftest import ROOT

    saved = json.loads((ROOT / "docs" / "bench-2026-12-22.json").read_text())
    text = "\n".join(pipeline_section(saved))
    assert "### Live capacity" in text and "| 8 | yes | yes | 32.5 |" in text


def test_the_x_servers_cpu_is_read_from_proc_for_the_pid_handed_over(monkeypatch):
    """A window child reads the CPU of the Xvfb it draws on from /proc (here the test's own process stands in for
    it: its CPU grows by what the test burns); without a pid handed over (the user's display) there is no figure."""
    import os
    import time

    from imurig.cli.bench._window import X_SERVER_PID_ENV, window_env, x_server_cpu_s

    monkeypatch.delenv(X_SERVER_PID_ENV, raising=False)
    assert x_server_cpu_s() is None
    assert X_SERVER_PID_ENV not in window_env(":99")              # no private Xvfb serves :99
    monkeypatch.setenv(X_SERVER_PID_ENV, str(os.getpid()))
    before, p0 = x_server_cpu_s(), time.process_time()
    while time.process_time() - p0 < 0.3:
        pass
    grown = x_server_cpu_s() - before
    assert 0.2 <= grown <= 0.5
