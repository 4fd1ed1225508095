"""Where the benchmarks find the bundled data (``replay_logs/``): the source tree, or the current folder when
imurig is installed as a package and run from a checkout."""
from __future__ import annotations

from pathlib import Path

from imurig.errors import InputError

SOURCE_TREE = Path(__file__).resolve().parents[2]   # cli/bench/_data.py -> the checkout


def bundled_file(relative: str) -> Path:
    """The path of ``relative`` (e.g. ``replay_logs/broad07_xsens.mcap``) in the source tree or the current folder.

    Raises :class:`InputError` saying where it looked when neither has it.
    """
    candidates = [SOURCE_TREE / relative, Path.cwd() / relative]
    for path in candidates:
        if path.is_file():
            return path
    raise InputError(f"{relative}: bundled data not found in {' or '.join(str(p.parent) for p in candidates)}; "
                     f"run imurig bench from the imurig repository folder")
