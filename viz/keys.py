"""The keys of the view window, live and in replay: one table that binds them, that ``h`` shows and that the
commands' ``--help`` prints, so the three never disagree.

Binding a key takes it from pyvista and VTK: pyvista's own callback for it is removed (``+``/``-`` change the line
width there, ``q`` grabs a screenshot) and VTK's character handling of it is stopped (``f`` flies the camera to the
picked point, ``r`` resets the camera, ``q``/``e`` end the interactor). This module imports nothing heavy: the
command line builds its ``--help`` from it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

#: seconds a key's answer stays on screen
MESSAGE_S = 4.0


@dataclass(frozen=True)
class Key:
    """One entry of the key table: the VTK key symbols it binds, how the help writes it, what it does, and where
    it is bound (``live``, ``replay`` or both)."""

    keysyms: tuple[str, ...]
    label: str
    what: str
    modes: tuple[str, ...] = ("live", "replay")


KEYS = (
    Key(("space",), "space", "play / pause", ("replay",)),
    Key(("plus", "minus"), "+ / -", "speed x2 / x0.5", ("replay",)),
    Key(("period", "comma"), ". / ,", "step 0.1 s (paused)", ("replay",)),
    Key(("Right", "Left"), "right / left", "seek +/-5 s", ("replay",)),
    Key(("Home",), "home", "restart", ("replay",)),
    Key(("t",), "t", "tare: every body to its rig pose"),
    Key(("T",), "T", "tare the heading only (keeps the tilt)"),
    Key(("a",), "a", "align IMU world to mocap (--reference)", ("live",)),
    Key(("m",), "m", "mark: a numbered mark in the recording", ("live",)),
    Key(("r",), "r", "pause / resume recording", ("live",)),
    Key(("f",), "f", "follow the body / fixed camera"),
    Key(("h",), "h", "this help"),
    Key(("q",), "q", "quit"),
)


def keys_for(mode: str) -> tuple[Key, ...]:
    """The keys bound in ``mode`` (``live`` or ``replay``), in the order the help lists them."""
    if mode not in ("live", "replay"):
        raise ValueError(f"mode must be live or replay, got {mode!r}")
    return tuple(k for k in KEYS if mode in k.modes)


def help_text(mode: str) -> str:
    """What ``h`` shows: one key a line."""
    keys = keys_for(mode)
    width = max(len(k.label) for k in keys)
    return "\n".join(f"{k.label:<{width}}  {k.what}" for k in keys)


def help_sentence(mode: str) -> str:
    """The keys as one sentence, for a command's ``--help``."""
    said = {"this help": "list the keys"}
    return "Keys in the window: " + ", ".join(f"{k.label} {said.get(k.what, k.what)}" for k in keys_for(mode)) + "."


def bind(plotter, actions: dict[str, Callable[[], str | None]], say: Callable[[str], None] | None = None) -> None:
    """Bind key symbols to actions in a pyvista plotter, taking each key from pyvista and VTK (module docstring).

    ``actions`` maps a VTK key symbol to a function of no arguments; what it returns (a short text) goes to
    ``say``, the view's message line.
    """
    for keysym, action in actions.items():
        plotter.clear_events_for_key(keysym)
        plotter.add_key_event(keysym, _answering(action, say))
    iren = getattr(plotter.iren, "interactor", None)
    if iren is None:
        return
    taken = frozenset(actions)

    def swallow(obj, _event) -> None:
        # VTK's interactor style acts on the same key in its CharEvent handler (fly-to, reset camera, exit):
        # observed with a higher priority, the event is stopped here for the keys we own.
        if obj.GetKeySym() in taken:
            obj.GetCommand(tag).SetAbortFlag(1)

    tag = iren.AddObserver("CharEvent", swallow, 10.0)


def _answering(action, say):
    def run() -> None:
        text = action()
        if text and say is not None:
            say(text)

    return run
