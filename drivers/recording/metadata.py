"""The metadata record of a session: imurig version, host, command line, start time, protocol, ports, rig file."""
from __future__ import annotations

import shlex
import socket
import sys
import time
from pathlib import Path

from imurig.errors import InputError


def session_metadata(protocol: str | None = None, port: str | None = None, rig_path: str | Path | None = None,
                     argv: list[str] | None = None, *, host_info: bool = True, **extra) -> dict[str, str]:
    """The metadata record of a session: imurig version, host, command line, start time and rig file contents.

    Parameters
    ----------
    host_info : False leaves out the host name and the command line (which hold this machine's name, paths and
        port names); the writer stores whatever metadata it is given.
    protocol, port : the wire protocol and port of a one-port session (convert and replay read ``protocol``).
    rig_path : the rig file; its text is stored under ``rig`` (an unreadable file raises :class:`InputError`).
    argv : the command line (default ``sys.argv``).
    extra : more ``key=value`` pairs, stored as strings.
    """
    from imurig import __version__

    meta = {"imurig_version": __version__}
    if host_info:
        meta["host"] = socket.gethostname()
        meta["command_line"] = shlex.join(sys.argv if argv is None else argv)
    meta["started_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    meta["python"] = sys.version.split()[0]
    if protocol:
        meta["protocol"] = protocol
    if port:
        meta["port"] = port
    if rig_path is not None:
        try:
            meta["rig"] = Path(rig_path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{rig_path}: cannot read the rig file ({exc})") from None
        meta["rig_path"] = str(rig_path)
    meta.update({k: str(v) for k, v in extra.items()})
    return meta


def rig_metadata(rig_path: str | None) -> dict[str, str]:
    """The metadata keys that carry a rig file into a recording (``rig``: its text, ``rig_path``), so that
    ``imurig convert`` and others find the same frames later; empty without a rig file."""
    if not rig_path:
        return {}
    try:
        return {"rig": Path(rig_path).read_text(encoding="utf-8"), "rig_path": str(rig_path)}
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{rig_path}: cannot read the rig file ({exc})", param="rig") from None


def recording_metadata(settings: list, host_info: bool = True, **extra: str) -> dict[str, str]:
    """The metadata a recording made by a command starts with: imurig version, host, command line, start time and
    the ports with their baud, protocol and transport (``serial``, ``tcp``, ``udp``, ``ble``; comma-separated, in
    order; a link has no baud: empty); ``host_info=False`` leaves out the host name and the command line
    (``--no-host-info``)."""
    from imurig import __version__
    from imurig.drivers.links.address import is_link, parse_link

    host = {"host": socket.gethostname(), "command_line": shlex.join(["imurig", *sys.argv[1:]])} if host_info else {}
    return {"imurig_version": __version__, **host,
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "ports": ",".join(p for p, _, _ in settings),
            "baud": ",".join("" if b is None else str(b) for _, b, _ in settings),
            "protocol": ",".join(p for _, _, p in settings),
            "transport": ",".join(parse_link(p).transport if is_link(p) else "serial" for p, _, _ in settings),
            **extra}
