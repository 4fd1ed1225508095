"""Helpers the subcommands share: output files, parsing of vector options."""
from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path

from imurig.errors import InputError


@contextmanager
def open_output(path: str | None):
    """A text file to write, or stdout when ``path`` is None or ``-``."""
    if path in (None, "-"):
        yield sys.stdout
        return
    p = Path(path)
    if p.parent and not p.parent.exists():
        raise InputError(f"{p}: folder {p.parent} does not exist")
    with open(p, "w", newline="") as f:
        yield f


def parse_baud(text: str) -> int | None:
    """``--baud``: a positive line rate, or None for ``auto`` (detect it)."""
    if text == "auto":
        return None
    try:
        baud = int(text)
    except ValueError:
        baud = 0
    if baud <= 0:
        raise InputError(f"--baud takes a positive rate (e.g. 115200) or 'auto', got {text!r}")
    return baud


def parse_floats(text: str, count: int, option: str) -> list[float]:
    """``"1,2,3"`` -> floats, or an InputError naming the option and the expected form."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count:
        example = ",".join(["0"] * count)
        raise InputError(f"{option} takes {count} comma-separated numbers (e.g. {example}), got {text!r}")
    return values
