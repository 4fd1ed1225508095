"""``imurig check``: score orientation against optical markers or a reference (metrics.json, plots, report)."""
from __future__ import annotations

from imurig.errors import NotYetAvailable


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="score orientation against optical markers or a reference (metrics.json, plots, report)", description="Score orientation against optical markers or a reference (metrics.json, plots, report). Not yet available: lands with issue 6.")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotYetAvailable("'imurig check' is not yet available (issue 6)")
