"""``imurig record``: record a serial port to an .mcap file (raw bytes with receive times)."""
from __future__ import annotations

from imurig.errors import NotYetAvailable


def add_parser(sub) -> None:
    p = sub.add_parser("record", help="record a serial port to an .mcap file (raw bytes with receive times)", description="Record a serial port to an .mcap file (raw bytes with receive times). Not yet available: lands with issue 3.")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotYetAvailable("'imurig record' is not yet available (issue 3)")
