"""Shared pieces of the tests with the field's own clients (Foxglove's WebSocket client under node, headless
Chromium, Rerun's command line): each is installed by ``.ci/run``; where one is missing a test skips naming what
to install, except under CI (``CI`` set), where a missing client fails the test: there they must run."""
from __future__ import annotations

import os

import pytest


def require(found: bool, what: str) -> None:
    """Skip (or, under CI, fail) unless ``found``; ``what`` says what is missing and how to install it."""
    if found:
        return
    if os.environ.get("CI"):
        pytest.fail(f"{what} (CI installs it in .ci/run: these tests must run there)")
    pytest.skip(what)
