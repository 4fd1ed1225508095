"""``imurig live``: show live IMUs from a serial port or rig file in the ribbon view."""
from __future__ import annotations

from imurig.errors import NotYetAvailable


def add_parser(sub) -> None:
    p = sub.add_parser("live", help="show live IMUs from a serial port or rig file in the ribbon view", description="Show live IMUs from a serial port or rig file in the ribbon view. Not yet available: lands with issue 5.")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotYetAvailable("'imurig live' is not yet available (issue 5)")
