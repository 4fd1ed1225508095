"""Headless rendering set-up: EGL through Mesa when there is no display."""
from __future__ import annotations

import os


def prefer_offscreen() -> None:
    """Pick VTK's EGL window when no X display is set, before pyvista is imported (skips the X probe)."""
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
