"""A recording written anew from what is in hand: a raw capture's reads with their decoded samples, or everything
a recording read back holds (``imurig convert``'s clean, indexed copy of a cut or damaged file), each with computed
channels merged in, all in log-time order."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

from imurig.drivers.recording.codec import sample_to_json
from imurig.drivers.recording.contents import Recording
from imurig.drivers.recording.writer import RecordingWriter
from imurig.errors import InputError

def capture_entries(chunks: Iterable[tuple[float, bytes]], port: str, decoder, start_ns: int,
                    open_event: dict) -> tuple[list, int]:
    """The entries of a raw capture's recording: ``open_event`` at ``start_ns``, each read ``(t_s, bytes)`` at
    ``start_ns + t_s`` with the samples ``decoder`` makes of it at the same log time, the samples its flush gives,
    and a close event. Returns the entries (for :func:`write_entries`) and the number of samples."""
    entries = [(start_ns, 1, "event", open_event)]
    log_ns = start_ns
    n_samples = 0
    for t, data in chunks:
        log_ns = start_ns + int(round(t * 1e9))
        entries.append((log_ns, 0, "raw", (port, data)))
        for s in decoder.feed(data, t):
            entries.append((log_ns, 2, "sample", (s.sensor_id, sample_to_json(s))))
            n_samples += 1
    for s in decoder.flush():
        entries.append((log_ns, 2, "sample", (s.sensor_id, sample_to_json(s))))
        n_samples += 1
    entries.append((log_ns, 1, "event", {"event": "close", "port": port}))
    return entries, n_samples


def write_recording(out: Path, rec: Recording, meta: dict, computed: list[tuple] = (),
                    replaced: Callable[[str], bool] | None = None) -> int:
    """Everything ``rec`` holds, with ``meta`` as its metadata and the ``computed`` messages in place of the other
    channels whose topic is ``replaced``, written to ``out`` in log-time order; returns the number of messages."""
    entries = [(t, 0, "raw", (port, data)) for port, reads in rec.raw.items() for t, data in reads]
    entries += [(t, 1, "event", ev) for t, ev in rec.events]
    entries += [(t, 2, "sample", (sensor, obj)) for sensor, objs in rec.samples.items() for t, obj in objs]
    for topic, messages in rec.other.items():
        if replaced is not None and replaced(topic):
            continue                                   # computed anew
        info = rec.channels[topic]
        entries += [(t, 3, "other", (topic, data, info.message_encoding, info.schema)) for t, data in messages]
    return write_entries(out, meta, entries, computed)


def write_entries(out: Path, meta: dict, entries: list, computed: list[tuple]) -> int:
    """Write the copied entries ``(log_time_ns, order, kind, payload)`` and the computed messages (a
    ``MessageList``'s: ``(log_time_ns, topic, data, message_encoding, schema)``) merged in log-time
    order, so that the chunks cover short, disjoint time ranges; returns the number of messages. A file that
    fails raises :class:`InputError`."""
    entries = entries + [(t, 4, "other", (topic, data, encoding, schema))
                         for t, topic, data, encoding, schema in computed]
    entries.sort(key=lambda e: (e[0], e[1]))
    with RecordingWriter(out, metadata=meta, flush_thread=False, flush_interval_s=float("inf")) as w:
        for t, _, what, payload in entries:
            if what == "raw":
                w.write_raw_log_time(payload[0], payload[1], t)
            elif what == "event":
                w.write_event_object(payload, t)
            elif what == "sample":
                w.write_sample_log_time(payload[0], payload[1], t)
            else:
                topic, data, encoding, schema = payload
                w.write_message(topic, data, t, encoding, schema)
    if w.error is not None:
        raise InputError(f"cannot write the recording: {w.error_text}") from w.error
    return len(entries)
