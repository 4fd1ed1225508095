"""The container's format: its topics, the MCAP magic, the JSON Schemas of ``/samples/<sensor>`` and ``/events``, a
channel's schema, and the one sample <-> JSON mapping (see ``docs/recording.md``)."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:   # numpy comes with drivers.sample: keep the recorder's import light for the serial edge
    from imurig.drivers.sample import Sample

RAW_TOPIC_PREFIX = "/raw/"
SAMPLES_TOPIC_PREFIX = "/samples/"
EVENTS_TOPIC = "/events"
METADATA_NAME = "imurig"
MCAP_MAGIC = b"\x89MCAP0\r\n"

#: No record of an imurig recording comes near this; a longer one is treated as damage, never allocated.
RECORD_SIZE_LIMIT = 1 << 28   # 256 MiB

def _vector(n: int, description: str) -> dict:
    """The JSON Schema of an ``n``-number array field (null where a value is not finite)."""
    return {"type": "array", "items": {"type": ["number", "null"]}, "minItems": n, "maxItems": n,
            "description": description}


#: JSON Schema of a decoded sample (``/samples/<sensor>``). Fields that a sample does not have are left out.
SAMPLE_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "imurig.Sample",
    "description": "One decoded IMU sample, SI units, sensor frame (imurig drivers.sample.Sample).",
    "type": "object",
    "properties": {
        "t_s": {"type": "number", "description": "device time in s (host receive time when flags has bit 2)"},
        "gyro_rad_s": _vector(3, "angular rate, sensor frame, rad/s"),
        "accel_m_s2": _vector(3, "specific force, sensor frame, m/s²"),
        "mag": _vector(3, "magnetic field, sensor frame, in mag_unit"),
        "mag_unit": {"type": "string", "description": "uT, gauss or au"},
        "quat_wxyz": _vector(4, "device orientation q_ref_sensor, scalar first"),
        "delta_q_wxyz": _vector(4, "device rotation increment over the sample interval, scalar first"),
        "delta_theta_rad": _vector(3, "device angle increment, rad, over delta_t_s"),
        "delta_t_s": {"type": "number", "description": "integration interval of delta_theta_rad, s"},
        "counter": {"type": "integer", "description": "device packet/sample counter, unwrapped"},
        "flags": {"type": "integer", "description": "bit 0 gap before, bit 1 saturated, bit 2 host time"},
    },
    "required": ["t_s", "flags"],
}

#: JSON Schema of an event (``/events``): ``event`` names the kind, the other fields depend on it.
EVENT_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "imurig.Event",
    "description": "open, close, error, reconnect, baud, mark (imurig recording event)",
    "type": "object",
    "properties": {
        "event": {"type": "string"},
        "port": {"type": "string"},
        "baud": {"type": "integer"},
        "protocol": {"type": "string"},
        "device": {"type": "string"},
        "message": {"type": "string"},
    },
    "required": ["event"],
}

@dataclass(frozen=True)
class ChannelSchema:
    """The schema of a channel: ``name`` (``sensor_msgs/msg/Imu``), ``encoding`` (``ros2msg``, ``jsonschema``)
    and its text as ``data``, as MCAP and the Foxglove WebSocket protocol carry it."""

    name: str
    encoding: str
    data: bytes


_VECTOR_FIELDS = ("gyro_rad_s", "accel_m_s2", "mag", "quat_wxyz", "delta_q_wxyz", "delta_theta_rad")


def sample_to_json(sample: Sample) -> dict:
    """The JSON object of a sample as written on ``/samples/<sensor>`` (fields that are None are left out)."""
    out: dict = {"t_s": sample.t_s}
    for name in _VECTOR_FIELDS:
        value = getattr(sample, name)
        if value is not None:
            out[name] = list(value)
    if sample.mag is not None and sample.mag_unit:
        out["mag_unit"] = sample.mag_unit
    if sample.delta_t_s is not None:
        out["delta_t_s"] = sample.delta_t_s
    if sample.counter is not None:
        out["counter"] = sample.counter
    out["flags"] = sample.flags
    return out


_float_text = float.__repr__          # what json writes for a float (shortest text that reads back the same)
_int_text = int.__repr__
_VECTOR_OPEN = {name: f', "{name}": [' for name in _VECTOR_FIELDS}


def sample_json_bytes(sample: Sample) -> bytes:
    """The ``/samples/<sensor>`` message of ``sample``: exactly the bytes of ``json.dumps(sample_to_json(sample))``
    (NaN and infinities as null), built without the dict and the encoder object: ~5 µs for a sample of nine floats,
    against ~10. Every sample a live reader decodes is recorded on the reader's thread, which holds the GIL the GUI
    thread waits for."""
    try:
        parts = ['{"t_s": ', _float_text(sample.t_s)]
        for name in _VECTOR_FIELDS:
            value = getattr(sample, name)
            if value is not None:
                parts += (_VECTOR_OPEN[name], ", ".join(map(_float_text, value)), "]")
        if sample.mag is not None and sample.mag_unit:
            parts += (', "mag_unit": ', json.encoder.encode_basestring_ascii(sample.mag_unit))
        if sample.delta_t_s is not None:
            parts += (', "delta_t_s": ', _float_text(sample.delta_t_s))
        if sample.counter is not None:
            parts += (', "counter": ', _int_text(sample.counter))
        parts += (', "flags": ', _int_text(sample.flags), "}")
    except TypeError:                 # a value that is not a float or an int: json's own rules (and errors)
        return _sample_json_text(sample_to_json(sample)).encode()
    text = "".join(parts)
    if "nan" in text or "inf" in text:          # float text of a non-finite value (no field name has either)
        return _sample_json_text(sample_to_json(sample)).encode()
    return text.encode()


def _sample_json_text(sample_json: dict) -> str:
    try:
        return json.dumps(sample_json, allow_nan=False)
    except ValueError:
        return json.dumps(_finite_or_null(sample_json), allow_nan=False)


def sample_from_json(sensor_id: str, obj: dict) -> Sample | None:
    """The :class:`Sample` of a ``/samples/<sensor>`` message, or None when the object is not one."""
    from imurig.drivers.sample import Sample

    try:
        kwargs = {"sensor_id": sensor_id, "t_s": float(obj["t_s"]), "flags": int(obj.get("flags", 0))}
        for name in _VECTOR_FIELDS:
            if name in obj:
                kwargs[name] = tuple(math.nan if v is None else float(v) for v in obj[name])
        if "mag" in obj:
            kwargs["mag_unit"] = str(obj.get("mag_unit", ""))
        if "delta_t_s" in obj:
            kwargs["delta_t_s"] = float(obj["delta_t_s"])
        if "counter" in obj:
            kwargs["counter"] = int(obj["counter"])
        return Sample(**kwargs)
    except (KeyError, TypeError, ValueError, AttributeError):
        return None


def _finite_or_null(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_null(v) for v in obj]
    return obj


def _json_or_raw(data: bytes) -> dict:
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return {"raw": data.hex()}
    return obj if isinstance(obj, dict) else {"value": obj}
