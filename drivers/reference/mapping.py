"""Which streamed names belong to which rig body: the rig file's ``markers = [...]`` (labelled markers of the
stream, a cluster whose technical frame is the body's reference) or ``reference = "NAME"`` (a 6DOF body the mocap
streams), the same keys ``imurig check`` reads.

Duck-typed on the rig's bodies (anything with ``name``, ``markers``, ``reference``, and ``sensor``), so the drivers
need not know the rig model. Names match as ``MarkerData.index`` matches a file's labels: exactly, else the one
streamed name that is it behind a subject prefix (``Subject:NAME``), else the one that matches ignoring case.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np

from imurig.errors import InputError


def match_name(name: str, names: tuple[str, ...] | list[str]) -> int | None:
    """The index of ``name`` among ``names`` (exact, behind a ``Subject:`` prefix, or ignoring case), or None."""
    names = list(names)
    if name in names:
        return names.index(name)
    for match in (lambda label: label.rsplit(":", 1)[-1] == name,
                  lambda label: label.rsplit(":", 1)[-1].lower() == name.lower()):
        hits = [i for i, label in enumerate(names) if match(label)]
        if len(hits) == 1:
            return hits[0]
    return None


@dataclass(frozen=True)
class BodyMapping:
    """One rig body's share of the stream: ``kind`` ``"markers"`` (``names``: the streamed labels of its cluster,
    in the rig file's order) or ``"body"`` (``names``: the one streamed 6DOF body)."""

    body: str
    kind: str
    names: tuple[str, ...]

    def markers_of(self, frame) -> np.ndarray:
        """(k, 3) positions, m, of this body's markers in a :class:`ReferenceFrame` (NaN rows: not seen, or not in
        this frame's names)."""
        out = np.full((len(self.names), 3), np.nan)
        index = {n: i for i, n in enumerate(frame.marker_names)}
        for k, n in enumerate(self.names):
            i = index.get(n)
            if i is not None:
                out[k] = frame.marker_position_m[i]
        return out

    def pose_of(self, frame) -> tuple[np.ndarray, np.ndarray]:
        """``(position_m (3,), q_lab_body (4,))`` of this 6DOF body in a frame (NaN: not seen or not in it)."""
        try:
            i = frame.body_names.index(self.names[0])
        except ValueError:
            return np.full(3, np.nan), np.full(4, np.nan)
        return frame.body_position_m[i], frame.q_lab_body[i]


def map_bodies(bodies: Iterable, streamed_bodies: tuple[str, ...], streamed_markers: tuple[str, ...],
               url: str = "the reference stream") -> dict[str, BodyMapping]:
    """``{rig body name: BodyMapping}`` for every body whose rig table has ``markers`` or ``reference``.

    Raises :class:`InputError` naming the body and what it asked for, and listing the names the stream has, when
    a marker or a 6DOF body is not streamed; and when no body names a reference at all."""
    bodies = list(bodies)
    streamed = (f"the stream has 6DOF bodies {', '.join(streamed_bodies) or '(none)'} and labelled markers "
                f"{', '.join(streamed_markers) or '(none)'}")
    out: dict[str, BodyMapping] = {}
    for b in bodies:
        markers = getattr(b, "markers", None)
        reference = getattr(b, "reference", None)
        if markers:
            idx = [match_name(m, streamed_markers) for m in markers]
            missing = [m for m, i in zip(markers, idx) if i is None]
            if missing:
                raise InputError(f"{url}: body {b.name!r}: marker(s) {', '.join(missing)} not streamed; {streamed}",
                                 param="rig")
            out[b.name] = BodyMapping(b.name, "markers", tuple(streamed_markers[i] for i in idx))
        elif reference:
            i = match_name(reference, streamed_bodies)
            if i is None:
                raise InputError(f"{url}: body {b.name!r}: reference = {reference!r} is not a streamed 6DOF body; "
                                 f"{streamed}", param="rig")
            out[b.name] = BodyMapping(b.name, "body", (streamed_bodies[i],))
    if not out:
        raise InputError(f"{url}: no rig body names its reference; add markers = [\"A1\", \"A2\", \"A3\"] (labelled "
                         f"markers) or reference = \"NAME\" (a 6DOF body) to the bodies to track; {streamed}",
                         param="rig")
    return out
