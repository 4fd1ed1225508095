"""The ``imurig`` command line. Each subcommand lives in ``imurig/commands/<name>.py`` with
``add_parser(subparsers)`` and ``run(args) -> int``; this module only dispatches and turns user errors into a
one-line message (``--debug`` shows the traceback)."""
from __future__ import annotations

import argparse
import importlib
import sys

from imurig import __version__
from imurig.errors import ImurigError

# Order is the order of `imurig --help`.
COMMANDS = ("decode", "integrate", "replay", "live", "record", "check", "convert", "devices", "bench")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="imurig",
        description="Raw IMU byte streams to orientation you can see and trust: decode, integrate, view, check.",
    )
    parser.add_argument("--version", action="version", version=f"imurig {__version__}")
    parser.add_argument("--debug", action="store_true", help="show Python tracebacks for errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"imurig.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except ImurigError as exc:
        if args.debug:
            raise
        print(f"imurig {args.command}: error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", 1)
    except KeyboardInterrupt:
        print(f"imurig {args.command}: interrupted", file=sys.stderr)
        return 130
