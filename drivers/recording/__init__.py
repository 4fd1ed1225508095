"""The recording container: one MCAP file per session holding the exact bytes of every ``read()`` with receive
times, events, decoded samples and metadata; written live or in batch, read back (and repaired) whatever its damage.

One file per session (see ``docs/recording.md``): raw bytes on ``/raw/<port>`` (one message per read, never
coalesced), events on ``/events`` (JSON), decoded samples on ``/samples/<sensor>`` (JSON with a JSON Schema, a
convenience copy that Foxglove and PlotJuggler can plot) and one ``imurig`` metadata record.

One job per module:

- ``codec``: the format's constants (topics, magic, JSON Schemas, :class:`ChannelSchema`) and the sample <-> JSON
  mapping;
- ``metadata``: a session's metadata record (:func:`session_metadata`, :func:`rig_metadata`);
- ``mcap_stream``: the MCAP records of a file written as compressed chunks with their indexes, summary and footer;
- ``writer``: :class:`RecordingWriter`, thread-safe, a chunk closed and written at least every
  ``flush_interval_s`` by a timer thread, so a killed process loses at most the last fraction of a second;
- ``contents``: what a recording holds read back (:class:`Recording`, :class:`Hole`, :class:`ChannelInfo`,
  :func:`channel_lines`);
- ``parse``: the tolerant parser, which never trusts a length field: every record must fit in what is left of the
  file (memory-mapped, so nothing is allocated for a length that is not there), a file cut short reads back to its
  last whole record, a damaged record is skipped as a :class:`Hole` and the reading goes on at the next sound
  record, chunks are bounded in what they may decompress to, and duplicated or swapped chunks are read once, in
  log-time order; all of it reported (:attr:`Recording.truncated`, :attr:`Recording.holes`,
  :meth:`Recording.report_lines`). Nothing in a file is ever executed or unpickled;
- ``read``: :func:`read_recording` (a file) and :func:`read_recording_bytes` (bytes in memory);
- ``rewrite``: a recording written anew in log-time order with computed channels merged in: a raw capture's reads
  and samples, or a clean, indexed copy of everything a (cut, damaged) recording holds (``imurig convert``).
"""
from __future__ import annotations

from imurig.drivers.recording.codec import (
    EVENT_SCHEMA,
    EVENTS_TOPIC,
    MCAP_MAGIC,
    METADATA_NAME,
    RAW_TOPIC_PREFIX,
    RECORD_SIZE_LIMIT,
    SAMPLE_SCHEMA,
    SAMPLES_TOPIC_PREFIX,
    ChannelSchema,
    sample_from_json,
    sample_json_bytes,
    sample_to_json,
)
from imurig.drivers.recording.contents import ChannelInfo, Hole, Recording, channel_lines
from imurig.drivers.recording.mcap_stream import CHUNK_BYTES, DEFAULT_COMPRESSION, ZSTD_LEVEL
from imurig.drivers.recording.metadata import recording_metadata, rig_metadata, session_metadata
from imurig.drivers.recording.read import is_mcap, read_recording, read_recording_bytes
from imurig.drivers.recording.writer import RecordingWriter

__all__ = ["CHUNK_BYTES", "DEFAULT_COMPRESSION", "EVENTS_TOPIC", "EVENT_SCHEMA", "MCAP_MAGIC", "METADATA_NAME",
           "RAW_TOPIC_PREFIX", "RECORD_SIZE_LIMIT", "SAMPLES_TOPIC_PREFIX", "SAMPLE_SCHEMA", "ZSTD_LEVEL",
           "ChannelInfo", "ChannelSchema", "Hole", "Recording", "RecordingWriter", "is_mcap", "read_recording",
           "channel_lines", "read_recording_bytes", "recording_metadata", "rig_metadata", "sample_from_json", "sample_json_bytes",
           "sample_to_json", "session_metadata"]
