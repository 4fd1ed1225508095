"""``imurig devices``: list serial ports with their USB ids."""
from __future__ import annotations

from imurig.errors import NotYetAvailable


def add_parser(sub) -> None:
    p = sub.add_parser("devices", help="list serial ports with their USB ids", description="List serial ports with their USB ids. Not yet available: lands with issue 3.")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotYetAvailable("'imurig devices' is not yet available (issue 3)")
