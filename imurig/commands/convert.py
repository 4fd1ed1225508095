"""``imurig convert``: convert an .mcap recording to a samples CSV."""
from __future__ import annotations

from imurig.errors import NotYetAvailable


def add_parser(sub) -> None:
    p = sub.add_parser("convert", help="convert an .mcap recording to a samples CSV", description="Convert an .mcap recording to a samples CSV. Not yet available: lands with issue 3.")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotYetAvailable("'imurig convert' is not yet available (issue 3)")
