"""The view's options, shared by ``imurig replay`` and ``imurig live`` (and the picture suffixes their outputs
take): parsed here, turned into :class:`imurig.viz.view.ViewOptions` by :func:`view_options`."""
from __future__ import annotations

from imurig.errors import InputError

#: --colour: what the trails are coloured by; the error kinds need --reference
COLOURS = ("time", "speed", "point", "error", "heading-error", "inclination-error")
ERROR_COLOURS = {"error": "total", "heading-error": "heading", "inclination-error": "inclination"}
SCREENSHOT_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")   # what pyvista's screenshot writes
MOVIE_SUFFIXES = (".mp4", ".gif")


def add_view_options(p, live: bool) -> None:
    """The view's options, the same live and in replay (``--trail-s``, ``--path``, ``--no-labels``, ``--tube``,
    ``--follow``, ``--lean``, ``--size``)."""
    from imurig.viz.view import DEFAULT_TRAIL_S

    default = f"{DEFAULT_TRAIL_S:g} s" + ("" if live else " in a window, the whole log in a --screenshot or --movie")
    p.add_argument("--trail-s", metavar="S|all", default=None, type=parse_trail,
                   help=f"time window of the trails, older parts fading (default {default}; all: everything)")
    p.add_argument("--path", choices=("frame", "parallel"), default="frame",
                   help="frame: each point's frame-driven ribbon (width along its body's y axis); parallel: beside it, "
                        "the parallel-transport ribbon of the point's path (closed loops corrected), so that the "
                        "twist the path alone does not explain shows as the angle between the two (default frame)")
    p.add_argument("--no-labels", action="store_true", help="no names at the traced points and bodies")
    p.add_argument("--size", default="1024x768", metavar="WxH", help="window/image size in pixels (default 1024x768)")
    p.add_argument("--tube", action="store_true", help="sweep a tube (circular cross-section) instead of a ribbon")
    p.add_argument("--follow", action="store_true", help="camera follows the body (key f toggles)")
    p.add_argument("--lean", action="store_true",
                   help="no shaded sphere or gradient, unlit trail, the world axes drawn in the scene instead of "
                        "the corner marker: cheaper frames in software rendering")
    p.add_argument("--msaa", type=int, default=0, metavar="N",
                   help="anti-aliasing samples of the window (default 0: off; a software renderer, as on a machine "
                        "without a GPU, draws several times slower with 8; on a GPU 4 or 8 is cheap and smoother)")


def parse_trail(text: str) -> float:
    """``--trail-s``: seconds > 0, or ``all`` (infinity: everything)."""
    if text.strip().lower() in ("all", "inf"):
        return float("inf")
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0:
        import argparse

        raise argparse.ArgumentTypeError(f"takes seconds > 0 or 'all', got {text!r}")
    return value



def parse_size(text: str) -> tuple[int, int]:
    """``"800x600"`` -> (800, 600), or an InputError naming --size."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        w = h = 0
    if w < 64 or h < 64:
        raise InputError(f"--size takes WIDTHxHEIGHT in pixels, each at least 64 (e.g. 1024x768), got {text!r}")
    return w, h



def view_options(args, offscreen: bool, title: str):
    """The view's options from the command line (live and replay share them)."""
    import math

    from imurig.viz.view import DEFAULT_TRAIL_S, ViewOptions

    trail = args.trail_s if args.trail_s is not None else (math.inf if offscreen else DEFAULT_TRAIL_S)
    colour = args.colour
    error_label = "error"
    if colour in ERROR_COLOURS:
        error_label = {"total": "error", "heading": "heading error", "inclination": "inclination error"}[
            ERROR_COLOURS[colour]]
        colour = "error"
    return ViewOptions(colour=colour, tube=args.tube, follow=args.follow, lean=args.lean, title=title,
                       trail_s=None if math.isinf(trail) else trail, labels=not args.no_labels,
                       paths=("frame", "parallel") if args.path == "parallel" else ("frame",),
                       error_label=error_label)

