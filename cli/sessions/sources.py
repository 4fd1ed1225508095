"""The serial sources of a live or recording session: baud and protocol detected before the recording exists,
the detections written into it, and every port closed on the way out."""
from __future__ import annotations

import sys


def detect_sources(sources: dict, read_loop, command: str) -> None:
    """Detect each source's baud and protocol where they are "auto" (``SerialSource.detect``), before the recording
    exists (its metadata names them): each keeps the port it detected open and the bytes it read, which it
    records and decodes first when it starts. Notes go to stderr as ``imurig COMMAND: …``; on any failure every
    port detection left open is closed, and ``read_loop`` too, before the error goes on."""
    try:
        for src in sources.values():
            src.detect(report=lambda text: print(f"imurig {command}: {text}", file=sys.stderr))
            if src.detection is not None:
                print(f"imurig {command}: {src.detection.note}", file=sys.stderr)
    except BaseException:
        close_sources(sources, read_loop)
        raise


def close_sources(sources: dict, read_loop) -> None:
    """Stop every source (one never started closes the port its detection left open) and the read loop."""
    for src in sources.values():
        src.stop()
    read_loop.close()


def record_detections(writer, sources: dict) -> None:
    """Give each source the recording ``writer`` and write its detection (what was tried, what fitted) as a
    ``detected`` event."""
    for src in sources.values():
        src.set_recorder(writer)
        found = src.detection
        if found is not None:
            writer.write_event("detected", src.detected_at_s, port=found.port, text=found.note, baud=found.baud,
                               protocol=found.protocol,
                               frames_by_baud={str(b): n for b, n in found.frames_by_baud.items()})
