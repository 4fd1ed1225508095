"""Where the benchmarks find the bundled data (``replay_logs/``, 55 MB, not part of the installed package): a folder
given with ``imurig bench --data``, the source tree of an editable install, the checkout a regular install was made
from (pip records it in the distribution's ``direct_url.json``), or the current folder."""
from __future__ import annotations

import json
from pathlib import Path
from urllib.parse import unquote, urlparse

from imurig.errors import InputError

SOURCE_TREE = Path(__file__).resolve().parents[2]   # cli/bench/_data.py -> the checkout (editable install)
#: the parts that read the bundled data
NEEDS_DATA = ("accuracy", "view", "pipeline", "live", "recording", "check", "check_qmt", "allan",
              "joint_heading", "check_batch", "reference")
#: ``imurig bench --data DIR``: looked in first
data_root: Path | None = None


def installed_from() -> Path | None:
    """The local folder the installed imurig was built from (``pip install /path/to/imurig``), or None."""
    from importlib.metadata import distributions

    for dist in distributions(name="imurig"):     # the first that pip installed (a build's egg-info has none)
        try:
            url = json.loads(dist.read_text("direct_url.json") or "{}").get("url", "")
        except ValueError:
            continue
        if url.startswith("file://"):
            return Path(unquote(urlparse(url).path))
    return None


def roots() -> list[Path]:
    """The folders looked in for ``replay_logs/``, in order."""
    found = [data_root, SOURCE_TREE, installed_from(), Path.cwd()]
    out: list[Path] = []
    for root in found:
        if root is not None and root not in out:
            out.append(root)
    return out


def bundled_file(relative: str) -> Path:
    """The path of ``relative`` (e.g. ``replay_logs/broad07_xsens.mcap``) under the first of :func:`roots` that has it.

    Raises :class:`InputError` saying where it looked and what to give when none has it.
    """
    candidates = [root / relative for root in roots()]
    for path in candidates:
        if path.is_file():
            return path
    raise InputError(f"{relative}: the benchmarks read the imurig repository's replay_logs/ (not in the installed "
                     f"package) and found it in none of {', '.join(str(p.parent) for p in candidates)}: run imurig "
                     f"bench in a checkout of the repository, or give --data CHECKOUT")
