"""The latency bench's own logic on synthetic timelines: pairing writes and frames by the sample counter, frames
that show nothing new, dropped and duplicated samples, and the worst-run headline of sets of runs; and the
restamping of real Xbus messages that the counter comes from."""
from __future__ import annotations

import numpy as np
import pytest

from imurig.cli.bench._latency import (index_time_s, newest_latencies_ms, restamp_xsens, run_figures, sample_index,
                                       sets_summary)

RATE = 100.0


def _writes(n: int) -> np.ndarray:
    return 10.0 + np.arange(n) / RATE          # sample k written at 10 s + k/100


def test_pairing_follows_the_counter_not_the_order():
    written = _writes(10)
    # the stream lost sample 3 (never shown) and a frame showed 5 and 6 at once: a k-th-with-k-th pairing would
    # pair frame 4 (newest 6) with write 4; by counter it is write 6
    frames = [(written[0] + 0.004, 0), (written[1] + 0.004, 1), (written[2] + 0.004, 2), (written[4] + 0.004, 4),
              (written[6] + 0.007, 6), (written[7] + 0.005, 7)]
    lat, counts = newest_latencies_ms(written, frames)
    assert lat == pytest.approx([4.0, 4.0, 4.0, 4.0, 7.0, 5.0])
    assert counts["new"] == 6 and counts["nothing_new"] == 0
    assert counts["not_newest"] == 10 - 6         # 3 (lost), 5 (older in its frame), 8 and 9 (not yet shown)


def test_frames_that_show_nothing_new_are_not_counted():
    written = _writes(4)
    frames = [(written[0] + 0.003, 0), (written[0] + 0.013, None),     # an idle frame: no pose drawn
              (written[0] + 0.020, 0),                                   # the same newest again (a duplicate)
              (written[1] + 0.006, 1), (written[1] + 0.016, 0)]          # an older sample after a newer one
    lat, counts = newest_latencies_ms(written, frames)
    assert lat == pytest.approx([3.0, 6.0])
    assert counts == {"frames": 5, "new": 2, "nothing_new": 3, "unwritten": 0, "skipped": 0, "not_newest": 2}


def test_warm_up_and_unwritten_indices():
    written = _writes(6)
    frames = [(written[1] + 0.002, 1), (written[2] + 0.002, 2), (written[3] + 0.009, 3), (written[5] + 0.1, 9)]
    lat, counts = newest_latencies_ms(written, frames, skip=3)
    assert lat == pytest.approx([9.0])
    assert counts["skipped"] == 2 and counts["unwritten"] == 1 and counts["new"] == 1


def test_run_figures_percentiles():
    lat = np.arange(1, 101, dtype=float)                 # 1 .. 100 ms
    f = run_figures(lat)
    assert f["median"] == pytest.approx(50.5) and f["p99"] == pytest.approx(99.01) and f["max"] == 100.0
    assert f["samples"] == 100
    assert run_figures(np.array([]))["p99"] is None


def test_sets_summary_headline_is_the_worst_run_of_every_set():
    sets = [[{"p99": 12.0, "median": 8.0, "frame_hz": 70.0}, {"p99": 15.0, "median": 9.0, "frame_hz": 66.0}],
            [{"p99": 25.0, "median": 9.5, "frame_hz": 61.0}, {"p99": 11.0, "median": 7.0, "frame_hz": 72.0}],
            [{"p99": 13.0, "median": 8.5, "frame_hz": 68.0}, {"p99": 14.0, "median": 8.0, "frame_hz": 64.0}]]
    s = sets_summary(sets, goal_ms=21.7)
    assert s["worst"]["p99"] == 25.0 and s["worst"]["frame_hz"] == 61.0
    assert s["p99_each_run"] == [[12.0, 15.0], [25.0, 11.0], [13.0, 14.0]]
    assert s["worst_p99_each_set"] == [15.0, 25.0, 14.0]
    assert s["p99_median_of_runs"] == pytest.approx(13.5)
    assert s["frame_hz_worst"] == 61.0
    assert s["passes"] is False                          # one run of six over the goal fails the set
    sets[1][0]["p99"] = 21.0
    assert sets_summary(sets, goal_ms=21.7)["passes"] is True


def test_a_run_that_counted_nothing_is_the_worst():
    s = sets_summary([[{"p99": 30.0, "median": 9.0, "frame_hz": 60.0},
                       {"p99": None, "median": None, "frame_hz": 0.0}]], goal_ms=40.0)
    assert s["worst"]["p99"] is None and s["passes"] is False


def test_restamped_bundled_messages_decode_to_their_index():
    from imurig.cli.bench.view import _bundled_messages
    from imurig.drivers.xsens import XsensDecoder, checksum_ok

    messages = restamp_xsens(_bundled_messages(300), RATE)
    assert all(checksum_ok(m) for m in messages)
    samples = XsensDecoder("pty").feed(b"".join(messages))
    assert len(samples) == 300
    assert [s.counter for s in samples] == list(range(300))
    t = np.array([s.t_s for s in samples])
    assert t == pytest.approx(index_time_s(np.arange(300), RATE))
    assert [sample_index(v, RATE) for v in t] == list(range(300))
    # every other item is kept: the rates of turn are the recording's
    original = XsensDecoder("pty").feed(b"".join(_bundled_messages(300)))
    assert np.array([s.gyro_rad_s for s in samples]) == pytest.approx(np.array([s.gyro_rad_s for s in original]))


def test_the_view_section_leads_with_the_worst_run_and_names_both_windows():
    from imurig.cli.bench.markdown import view_section

    def runs(p99s, fps):
        return [{"p99": p, "median": 8.0, "frame_hz": f, "window": "1024x768"} for p, f in zip(p99s, fps)]

    r = {"latency_ms_window": sets_summary([runs([14.0, 19.5], [66, 64]), runs([23.1, 15.0], [61, 65])], 21.7),
         "latency_ms_window_lean": sets_summary([runs([9.0, 10.0], [90, 95])], 21.7),
         "replay_fps_full_body": {"each_run": [33.1, 31.4], "worst": 31.4, "sensors": 16, "window": "1024x768",
                                  "goal_fps": 30.0, "passes": True,
                                  "scope": "imurig replay replay_logs/full_body_xsens.mcap --rig "
                                           "replay_logs/full_body.toml, default window"}}
    md = "\n".join(view_section(r))
    default = next(line for line in md.splitlines() if line.startswith("| real window as `imurig live`"))
    assert "**23.1**" in default and "14, 19.5 / 23.1, 15" in default and default.endswith("| no |")
    lean = next(line for line in md.splitlines() if line.startswith("| real window, `--lean`"))
    assert "**10**" in lean and lean.endswith("| yes |")
    assert "draws 31.4 fps in the worst of 2 runs" in md
