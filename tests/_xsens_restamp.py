"""Xsens MTData2 messages with their device clock moved: the same motion as seen by a second IMU whose clock
started elsewhere (tests of several sensors on one time line)."""
from __future__ import annotations

import numpy as np


def restamp(message: bytes, ticks: int) -> bytes:
    """An MTData2 message with ``ticks`` added to its SampleTimeFine, checksum recomputed."""
    out = bytearray(message)
    pos, end = 4, 4 + out[3]
    while pos + 3 <= end:
        item, size = int.from_bytes(out[pos:pos + 2], "big"), out[pos + 2]
        if item == 0x1060:
            value = (int.from_bytes(out[pos + 3:pos + 7], "big") + ticks) % (1 << 32)
            out[pos + 3:pos + 7] = value.to_bytes(4, "big")
        pos += 3 + size
    out[-1] = (-sum(out[1:-1])) & 0xFF
    return bytes(out)


def restamp_chunks(chunks: list[tuple[float, bytes]], ticks: int) -> list[bytes]:
    """The chunks' bytes with every whole message re-stamped, cut at the same places (messages span reads)."""
    data = b"".join(d for _, d in chunks)
    pos = data.find(b"\xfa\xff\x36")        # an excerpt may start inside a message: keep that part as it is
    pos = max(pos, 0)
    out = bytearray(data[:pos])
    while pos + 4 <= len(data) and pos + 5 + data[pos + 3] <= len(data):
        length = data[pos + 3]
        assert data[pos:pos + 3] == b"\xfa\xff\x36", "not a stream of MTData2 messages"
        out += restamp(data[pos:pos + 5 + length], ticks)
        pos += 5 + length
    out += data[pos:]                      # a message cut by the end of the excerpt, as it was
    cuts = np.cumsum([0] + [len(d) for _, d in chunks])
    return [bytes(out[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]
