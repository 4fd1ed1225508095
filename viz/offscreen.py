"""Headless rendering set-up: EGL through Mesa when there is no display."""
from __future__ import annotations

import os


def prefer_offscreen() -> None:
    """Pick VTK's EGL window when no X display is set, before pyvista is imported (skips the X probe)."""
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def display_problem() -> str:
    """Why a window cannot be opened here ("" when it can): on Linux and the BSDs a window needs an X server
    (``DISPLAY``) that answers; VTK itself would fail later with an uncaught mismatch of window and interactor, or
    abort. macOS and Windows always have a display."""
    import sys

    if sys.platform in ("darwin", "win32", "cygwin"):
        return ""
    display = os.environ.get("DISPLAY")
    if not display:
        return "DISPLAY is not set"
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("X11")
    if name is None:
        return "libX11 is not installed"
    try:
        x11 = ctypes.CDLL(name)
    except OSError:
        return "libX11 cannot be loaded"
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    handle = x11.XOpenDisplay(display.encode())
    if not handle:
        return f"the X server at DISPLAY={display} does not answer"
    x11.XCloseDisplay(handle)
    return ""
