"""``imurig bench``: benchmark imurig against its peers (integration, decoding, view, latency)."""
from __future__ import annotations

from imurig.errors import NotYetAvailable


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="benchmark imurig against its peers (integration, decoding, view, latency)", description="Benchmark imurig against its peers (integration, decoding, view, latency). Not yet available: lands with issue 8.")
    p.set_defaults(run=run)


def run(args) -> int:
    raise NotYetAvailable("'imurig bench' is not yet available (issue 8)")
