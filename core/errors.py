"""The one error family of imurig, at the bottom of the import graph (every part may raise it).

Garbage from a device is never raised: decoders count it and resynchronise. These errors are for what a *user*
can fix (a wrong path, key, column or parameter); the message names the thing and says what to do. The library
names its own parameters (``param``), never a command-line flag: the command line puts its flag for that parameter
in front of the message (``--baud: ...``).
"""
from __future__ import annotations


class ImurigError(Exception):
    """A user-facing error: the CLI prints its message (no traceback unless ``--debug``) and exits 1.

    ``param`` names the library parameter the error is about (``"baud"``, ``"columns"``), or None.
    """

    def __init__(self, message: str, *, param: str | None = None) -> None:
        super().__init__(message)
        self.param = param


class InputError(ImurigError):
    """A file, port or parameter that is not what was expected."""


def require_module(module: str, extra: str, purpose: str) -> None:
    """Raise :class:`InputError` before any work when the optional ``module`` (an import name) that ``purpose``
    needs is not installed, naming the extra that brings it (``pip install "imurig[extra]"``)."""
    import importlib.util

    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):       # a parent package missing, or a broken one
        found = False
    if not found:
        raise InputError(f"{purpose} needs the {module} package: pip install \"imurig[{extra}]\"")
