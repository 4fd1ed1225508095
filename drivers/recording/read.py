"""Reading a recording: a file (memory-mapped) or bytes in memory into a :class:`Recording`, whatever damage it
holds (the tolerant parser is ``parse.py``)."""
from __future__ import annotations

import mmap
import os
from pathlib import Path

from imurig.drivers.recording.codec import MCAP_MAGIC, RECORD_SIZE_LIMIT
from imurig.drivers.recording.contents import Recording
from imurig.drivers.recording.parse import parse_recording
from imurig.errors import InputError


def is_mcap(path: str | Path) -> bool:
    """True if the file starts with the MCAP magic."""
    with open(path, "rb") as f:
        return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def read_recording(path: str | Path, record_size_limit: int = RECORD_SIZE_LIMIT, *,
                   keep_decoded: bool = True) -> Recording:
    """Read every whole message of an MCAP recording, tolerating a file that was cut short or damaged.

    ``keep_decoded=False`` keeps only what replay and decoding use (the raw reads and the events): the decoded
    copies (``/samples/`` JSON and the standard channels, most of a file's messages and ~9× its raw bytes in
    memory) are counted in :attr:`Recording.other_messages` but not kept.

    Any MCAP file is read (unchunked, or chunked without compression; chunks compressed with zstd/lz4 are read
    when ``zstandard``/``lz4`` is installed, else skipped with a note). A damaged record is skipped and reported
    as a hole (:attr:`Recording.holes`, with the log times it lost); reading resumes at the next sound record.
    Damage that runs to the end of the file (a record longer than what is left, or than ``record_size_limit``
    bytes, with nothing sound after it) is reported as a cut. Chunks may decompress to at most
    ``parse.CHUNK_UNCOMPRESSED_LIMIT`` bytes each and ``DECOMPRESSED_PER_FILE_BYTE`` times the file's
    size in all; the rest is refused.

    Raises :class:`InputError` if the file is missing, unreadable or is not MCAP; never for damage inside it.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such recording")
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size < len(MCAP_MAGIC) or f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise InputError(f"{path}: not an MCAP recording (no MCAP magic); a plain byte capture is read "
                                 f"with its protocol given", param="protocol")
            out = Recording(path=path, file_bytes=size)
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
                parse_recording(out, buf, size, record_size_limit, keep_decoded)
    except OSError as exc:
        raise InputError(f"{path}: cannot read the recording ({exc.strerror or exc})") from None
    return out


def read_recording_bytes(data: bytes | bytearray | memoryview, name: str = "<bytes>",
                         record_size_limit: int = RECORD_SIZE_LIMIT) -> Recording:
    """:func:`read_recording` of a recording held in memory (``name`` stands for its path in messages)."""
    if bytes(data[:len(MCAP_MAGIC)]) != MCAP_MAGIC:
        raise InputError(f"{name}: not an MCAP recording (no MCAP magic)")
    out = Recording(path=Path(name), file_bytes=len(data))
    parse_recording(out, memoryview(data), len(data), record_size_limit)
    return out
