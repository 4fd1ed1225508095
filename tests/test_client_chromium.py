"""The pages ``imurig check`` writes, opened in a real browser: Debian's ``chromium``, headless, driven over its
DevTools protocol (tests/_chromium_helpers.py; installed by .ci/run). A folder check of two bundled BROAD trials
writes ``summary.html`` and a ``report.html`` per trial: each page loads with nothing on the console or in the
browser's log, every plot image decodes at the size of its PNG, every link of the summary opens its report, and a
screenshot of each page is written (docs/check_report_chromium.png and docs/check_summary_chromium.png are two)."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from _chromium_helpers import Chromium, chromium_path
from _client_helpers import require
from conftest import BROAD, run_cli

PIL = pytest.importorskip("PIL.Image", reason="Pillow (a matplotlib dependency) reads the screenshots")

TRIALS = ("02_undisturbed_slow_rotation_B", "07_undisturbed_fast_rotation_B")
IMAGES = "Array.from(document.images).map(i => ({alt: i.alt, complete: i.complete, w: i.naturalWidth, " \
         "h: i.naturalHeight}))"


def _chromium() -> None:
    require(chromium_path() is not None, "chromium is not on PATH (Debian: apt-get install chromium)")


def _drawn(png) -> float:
    """The share of a screenshot's pixels that are not the white page."""
    img = np.asarray(PIL.open(png).convert("RGB")).astype(int)
    return float((np.abs(img - 255).sum(axis=2) > 30).mean())


def test_chromium_sees_a_broken_image_and_a_console_error(tmp_path):
    """The harness itself: a page with an image that does not decode and a script that logs an error and throws
    is reported as such (so that the checks below can fail)."""
    _chromium()
    page_file = tmp_path / "bad.html"
    page_file.write_text('<!doctype html><html><head><meta charset="utf-8"></head><body>'
                         '<img alt="bad" src="data:image/png;base64,iVBORw0KGgo="><img alt="gone" src="gone.png">'
                         '<script>console.error("imurig-test"); null.x;</script></body></html>')
    with Chromium() as browser:
        page = browser.open(page_file.as_uri())
        images = page.evaluate(IMAGES)
        problems = page.problems()
    assert [(i["alt"], i["w"]) for i in images] == [("bad", 0), ("gone", 0)]
    assert any("console.error: imurig-test" in p for p in problems), problems
    assert any(p.startswith("uncaught:") for p in problems), problems
    assert any("gone.png" in p for p in problems), problems                    # the browser's log of a failed load


def test_check_report_and_summary_render_in_chromium(tmp_path):
    """``imurig check`` of a folder of two BROAD trials (every estimator, with the ribbon); then, in Chromium, the
    summary and each report: no console error or warning, no failed load, each image complete and decoded at its
    PNG's own size (the three figures of a report: errors, sync, ribbon), each summary link opens a report whose
    title names its trial; the screenshots show the pages (a fair share of drawn pixels, as tall as the figures)."""
    _chromium()
    logs, out = tmp_path / "logs", tmp_path / "check"
    logs.mkdir()
    for trial in TRIALS:
        shutil.copy(BROAD / f"{trial}.hdf5", logs)
    run_cli("check", str(logs), "--jobs", "2", "-o", str(out))
    summary = out / "summary.html"
    assert summary.is_file()
    with Chromium() as browser:
        page = browser.open(summary.as_uri())
        assert page.problems() == []
        assert page.evaluate("document.querySelectorAll('table tr').length") == 1 + len(TRIALS)
        links = page.evaluate("Array.from(document.links).map(a => a.href)")
        assert links == [(out / t / "report.html").as_uri() for t in TRIALS]
        # a wide table scrolls in its own box: the page does not scroll sideways in a 1280-px window
        assert page.evaluate("document.documentElement.scrollWidth <= window.innerWidth")
        w, h = page.screenshot(tmp_path / "summary.png")
        assert w >= 1280 and h >= 900 and _drawn(tmp_path / "summary.png") > 0.02

        for trial, link in zip(TRIALS, links):
            report = browser.open(link)
            assert report.problems() == [], (trial, report.problems())
            assert report.evaluate("document.title") == f"imurig check: {trial}.hdf5"
            images = report.evaluate(IMAGES)
            assert [i["alt"] for i in images] == ["errors.png", "sync.png", "ribbon_error.png"]
            for image in images:
                with PIL.open(out / trial / image["alt"]) as png:
                    assert image["complete"] and (image["w"], image["h"]) == png.size, (trial, image)
            assert report.evaluate("document.documentElement.scrollWidth <= window.innerWidth"), trial
            w, h = report.screenshot(tmp_path / f"report_{trial}.png")
            assert h > sum(i["h"] for i in images) and _drawn(tmp_path / f"report_{trial}.png") > 0.1
