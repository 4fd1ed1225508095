"""Which protocol is this? Run every decoder on the first bytes of a stream and score the valid frames.

Used by ``imurig decode --protocol auto`` and by the serial transport when it tries baud rates, so it must be
quick on 1–4 kB: every decoder sees the same bytes once.
"""
from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass

from imurig.drivers.protocols import PROTOCOLS

#: bytes examined at most
DETECT_MAX_BYTES = 8192
#: a protocol must find this many valid frames …
MIN_FRAMES = 3
#: … covering at least this share of the bytes examined (other traffic may be interleaved)
MIN_COVERAGE = 0.25

_NUMBER = re.compile(rb"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
_SPLIT = re.compile(rb"[,;\t ]+")


@dataclass(frozen=True)
class Detection:
    """What :func:`detect_protocol` found: the protocol (None if nothing matched), its valid frames and a note."""

    protocol: str | None
    frames: int
    note: str


@dataclass(frozen=True)
class _Score:
    protocol: str
    frames: int
    coverage: float
    detail: str = ""


def preference() -> tuple[str, ...]:
    """Every registered protocol in the order that wins on equal coverage: the strongest frame check first, by
    each decoder class's ``detect_preference`` (then by name, so the order never depends on import order)."""
    return tuple(sorted(PROTOCOLS, key=lambda p: (PROTOCOLS[p].detect_preference, p)))


def _score_decoder(protocol: str, data: bytes) -> _Score:
    decoder = PROTOCOLS[protocol]()
    decoder.feed(data, 0.0)
    decoder.flush()
    st = decoder.stats
    covered = max(0, st.bytes_in - st.bytes_skipped)
    return _Score(protocol, st.frames, covered / len(data) if data else 0.0)


def _score_csv(data: bytes) -> _Score:
    """Lines of numbers only, the most common field count (at least 3 fields); the first, maybe cut, line is
    ignored."""
    lines = data.split(b"\n")[1:-1] if b"\n" in data else []
    counts: Counter[int] = Counter()
    sizes: Counter[int] = Counter()
    for line in lines:
        fields = _SPLIT.split(line.strip())
        if len(fields) >= 3 and all(_NUMBER.match(f) for f in fields):
            counts[len(fields)] += 1
            sizes[len(fields)] += len(line) + 1
    if not counts:
        return _Score("csv", 0, 0.0)
    width, frames = counts.most_common(1)[0]
    return _Score("csv", frames, sizes[width] / len(data), f"{width} numbers a line")


def detect_protocol(data: bytes) -> Detection:
    """Guess the wire protocol of ``data`` (the first bytes of a capture or port).

    Every registered decoder runs on the bytes (csv is probed for lines of numbers, its columns being the user's
    to give); the protocol whose valid frames cover the largest share of the bytes wins, provided it found at least
    :data:`MIN_FRAMES` frames covering :data:`MIN_COVERAGE` of the bytes. Equal coverage goes to the stronger frame
    check (:func:`preference`). ``note`` says what was found, or what was tried.
    """
    data = bytes(data[:DETECT_MAX_BYTES])
    order = preference()
    scores = [_score_csv(data) if p == "csv" else _score_decoder(p, data) for p in order]
    rank = {p: i for i, p in enumerate(order)}
    ok = [s for s in scores if s.frames >= MIN_FRAMES and s.coverage >= MIN_COVERAGE]
    ok.sort(key=lambda s: (-round(s.coverage, 2), rank[s.protocol]))
    tried = ", ".join(f"{s.protocol} {s.frames} frames" for s in scores)
    if not ok:
        return Detection(None, 0, f"no protocol matched {len(data)} bytes (tried: {tried})")
    best = ok[0]
    detail = f", {best.detail}" if best.detail else ""
    note = (f"{best.protocol}: {best.frames} valid frames covering {best.coverage:.0%} of the first "
            f"{len(data)} bytes{detail}")
    if len(ok) > 1:
        note += "; also matched: " + ", ".join(f"{s.protocol} ({s.coverage:.0%})" for s in ok[1:])
    return Detection(best.protocol, best.frames, note)


def better_protocol(data: bytes, protocol: str) -> Detection | None:
    """What :func:`detect_protocol` finds in ``data`` when that is a protocol other than ``protocol`` (the bytes gave
    no, or too few, frames as ``protocol``), else None."""
    found = detect_protocol(data)
    return None if found.protocol in (None, protocol) else found


def protocol_hint(data: bytes, protocol: str) -> str:
    """What to say when ``data`` gave no (or too few) frames as ``protocol``: "" when detection finds nothing
    better, else ``"the bytes look like <what was found>: give protocol <name>"`` (``imurig decode`` says it; the
    serial source's no-frames message says it with :func:`better_protocol`, the advice first)."""
    found = better_protocol(data, protocol)
    return "" if found is None else f"the bytes look like {found.note}: give protocol {found.protocol}"
