"""Shared by the recording, replay, capture and fuzz tests: real byte chunks, and recordings made from them."""
from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from conftest import BUNDLED_LOG

from drivers.recording import read_recording

PORT = "ttyUSB0"


@lru_cache(maxsize=1)
def bundled_chunks() -> tuple[tuple[float, bytes], ...]:
    """The raw reads of the bundled BROAD/Xsens recording as ``(t_s from the first read, bytes)``."""
    raw = read_recording(BUNDLED_LOG).raw[PORT]
    t0 = raw[0][0]
    return tuple(((t - t0) * 1e-9, data) for t, data in raw)


def write_with_sizes(path: Path, chunks, metadata: dict | None = None, t0_s: float = 1000.0) -> list[int]:
    """Record ``chunks`` to ``path``, flushing after each, and return the file size after each write.

    The sizes are where each message record ends on disk, found from the file system rather than from the
    reader under test.
    """
    from drivers.recording import RecordingWriter

    sizes = []
    with RecordingWriter(path, metadata=metadata or {"protocol": "xsens", "port": PORT}, flush_thread=False) as w:
        for t, data in chunks:
            w.write_raw(PORT, data, t0_s + t)
            w.flush()
            sizes.append(os.path.getsize(path))
    return sizes


_JSON_TYPES = {"number": (int, float), "integer": (int,), "string": (str,), "array": (list,), "object": (dict,)}


def check_json_schema(obj, schema: dict, where: str = "") -> None:
    """Assert ``obj`` fits the subset of JSON Schema that imurig's schemas use (type, properties, items,
    required, minItems/maxItems)."""
    kinds = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
    if obj is None:
        assert "null" in kinds, f"{where}: null is not {kinds}"
        return
    kind = next((k for k in kinds if k != "null" and isinstance(obj, _JSON_TYPES[k])), None)
    assert kind is not None and not isinstance(obj, bool), f"{where}: {obj!r} is not {kinds}"
    if kind == "object":
        for key in schema.get("required", ()):
            assert key in obj, f"{where}: missing required {key!r}"
        for key, value in obj.items():
            if key in schema.get("properties", {}):
                check_json_schema(value, schema["properties"][key], f"{where}.{key}")
    if kind == "array":
        assert schema.get("minItems", 0) <= len(obj) <= schema.get("maxItems", len(obj)), f"{where}: length"
        for i, item in enumerate(obj):
            check_json_schema(item, schema["items"], f"{where}[{i}]")
