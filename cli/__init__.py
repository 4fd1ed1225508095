"""The ``imurig`` command line. Each subcommand lives in ``cli/commands/<name>.py`` (``imurig.cli.commands``) with
``add_parser(subparsers)`` and ``run(args) -> int``; this module only dispatches and turns user errors into a
one-line message (``--debug`` shows the traceback)."""
from __future__ import annotations

import sys

# Nothing else is imported at module level: a Ctrl-C while Python imports this module (before main() runs) would
# give a traceback; every other import happens in main(), where a Ctrl-C ends with one line.

# Order is the order of `imurig --help`.
COMMANDS = ("decode", "integrate", "replay", "live", "record", "check", "calibrate", "noise", "export", "convert", "devices",
            "bench")


def build_parser():
    """The ``imurig`` argument parser, with every command's subparser."""
    import argparse
    import importlib

    parser = argparse.ArgumentParser(
        prog="imurig",
        description="Raw IMU byte streams to orientation you can see and trust: decode, integrate, view, check.",
    )
    from imurig import __version__

    parser.add_argument("--version", action="version", version=f"imurig {__version__}")
    parser.add_argument("--debug", action="store_true", help="show Python tracebacks for errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"imurig.cli.commands.{name}").add_parser(sub)
    return parser


def option_for(parser, command: str, param: str | None) -> str:
    """The command's flag for a library parameter (``baud`` -> ``--baud``), or "" when it has none: library errors
    name parameters, the command line names its flags."""
    import argparse

    if not param:
        return ""
    sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    command_parser = sub.choices.get(command) if sub is not None else None
    for action in command_parser._actions if command_parser is not None else ():
        if action.dest == param and action.option_strings:
            return max(action.option_strings, key=len)
    return ""


def main(argv: list[str] | None = None) -> int:
    try:
        from imurig.errors import ImurigError

        # Building the parser imports every command (about 1 s on a loaded machine): Ctrl-C there is a normal stop
        parser = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt as exc:
        print("imurig: interrupted", file=sys.stderr)
        return getattr(exc, "exit_code", 130)
    if not args.command:
        parser.print_help()
        return 2
    from imurig.cli.commands import _common

    _common.OUTPUTS.clear()
    try:
        return int(args.run(args) or 0)
    except (ImurigError, OSError) as exc:
        if args.debug:
            raise
        full = _common.no_room_error(exc)
        if full is not None:              # a full disk: one line, and no cut file left behind
            print(f"imurig {args.command}: error: {_common.no_room_message(full)}", file=sys.stderr)
            return 1
        if not isinstance(exc, ImurigError):
            raise
        flag = option_for(parser, args.command, exc.param)
        print(f"imurig {args.command}: error: {flag + ': ' if flag else ''}{exc}", file=sys.stderr)
        return getattr(exc, "exit_code", 1)
    except KeyboardInterrupt as exc:       # cli.signals.Interrupted knows its signal: 143 after SIGTERM
        print(f"imurig {args.command}: interrupted", file=sys.stderr)
        return getattr(exc, "exit_code", 130)
