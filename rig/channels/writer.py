"""The standard channels of a recording: what a rig's samples and poses look like to the field's viewers.

Per sensor ``/imu/<sensor>`` (``sensor_msgs/msg/Imu``: the decoded gyro and accelerometer with imurig's orientation
estimate) and, where the magnetometer has a unit in tesla, ``/mag/<sensor>`` (``sensor_msgs/msg/MagneticField``);
``/tf`` (``tf2_msgs/msg/TFMessage``: every sensor-driven body in its parent frame, one message per pose of the rig)
and ``/tf_static`` (the sensor mounts, the traced points, bodies rigid to their parent). All CDR (``ros2msg``
schemas, :mod:`imurig.rig.channels.messages`); frame ids and tree from the rig file
(:func:`imurig.rig.channels.messages.rig_frames`).

Times: a message's stamp is the time of its sample (or pose) on the host receive clock (the device clock mapped
onto it, ``drivers.clockmap``), in ns since the Unix epoch; its ``log_time`` is the same, so a viewer's timeline and
plots run at the device's own sample spacing.

Written two ways, with the same messages:

- :class:`StreamRecorder` runs a :class:`imurig.rig.stream.RigStream` (live and ``imurig record``) and writes the
  messages of what each :meth:`~StreamRecorder.step` completed;
- :func:`write_batch` poses whole sample blocks (``pose_batch``, ``imurig convert``, the bundled logs).

Both write the samples as the estimator took them: corrected by the sensor's calibration (the rig file's
``[sensor.ID]`` table, ``rig.calibrations``); the raw reads stay in the recording's raw channels.

They go to any number of *sinks* (:class:`MessageSink`: a :class:`imurig.drivers.recording.RecordingWriter`, the
live web view's server, a :class:`MessageList`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Mapping, Protocol, Sequence

import numpy as np

from imurig.drivers.recording import ChannelSchema
from imurig.drivers.sample import Sample, SampleBlock, concat_blocks
from imurig.rig.channels.messages import (
    IMU_SCHEMA,
    MAGNETIC_FIELD_SCHEMA,
    TESLA_PER_UNIT,
    TF_SCHEMA,
    ImuEncoder,
    MagneticFieldEncoder,
    TfEncoder,
    moving_transforms,
    rig_frames,
)
from imurig.rig.applied_calibration import calibrated_block
from imurig.rig.model import Rig
from imurig.rig.stream import (
    PoseFrame,
    RigStream,
    SensorSetup,
    StreamParams,
    block_rate_hz,
    pose_batch,
    rig_sensor_batches,
    rig_setup,
)

IMU_TOPIC_PREFIX = "/imu/"
MAG_TOPIC_PREFIX = "/mag/"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
CDR = "cdr"


def is_standard_topic(topic: str) -> bool:
    """True for the topics this module writes (what ``imurig convert`` recomputes)."""
    return topic in (TF_TOPIC, TF_STATIC_TOPIC) or topic.startswith((IMU_TOPIC_PREFIX, MAG_TOPIC_PREFIX))


class MessageSink(Protocol):
    """Where messages go: a recording, a WebSocket server, a list. A sink may also have ``write_messages(topic,
    datas, log_times_ns, message_encoding, schema)``, several messages of one topic in one call (a recording's)."""

    def write_message(self, topic: str, data: bytes, log_time_ns: int, message_encoding: str,
                      schema: ChannelSchema | None = None) -> None: ...


@dataclass
class MessageList:
    """A sink that keeps the messages: ``(log_time_ns, topic, data, message_encoding, schema)`` in order."""

    messages: list[tuple[int, str, bytes, str, ChannelSchema | None]] = field(default_factory=list)

    def write_message(self, topic: str, data: bytes, log_time_ns: int, message_encoding: str,
                      schema: ChannelSchema | None = None) -> None:
        self.messages.append((int(log_time_ns), topic, data, message_encoding, schema))


class PausableSink:
    """A sink (a recording) that can be paused: the messages stamped inside a pause are not written to it.

    ``clock()`` is now as a log time (ns; a recording's ``log_time_ns(time.monotonic())``). :meth:`pause` opens a
    pause at now and :meth:`resume` closes it; a message whose log time falls in a pause is dropped, whenever it
    comes (a sample read before the pause but posed after it is kept; one read during the pause and posed after
    it is not), so that the standard channels have the same hole as the raw reads a paused
    :class:`~imurig.drivers.serial_source.SerialSource` skips. ``/tf_static`` (the rig's fixed frames, written
    once) is always kept. Every other attribute is the sink's.
    """

    def __init__(self, sink: MessageSink, clock: Callable[[], int]) -> None:
        self.sink = sink
        self.clock = clock
        self.pauses: list[list[float]] = []     # [start_ns, end_ns] each; the open one ends at +inf
        self.dropped = 0                        # messages not written because they fell in a pause

    @property
    def paused(self) -> bool:
        return bool(self.pauses) and self.pauses[-1][1] == math.inf

    def pause(self) -> bool:
        """Start a pause now (False when already paused)."""
        if self.paused:
            return False
        self.pauses.append([self.clock(), math.inf])
        return True

    def resume(self) -> bool:
        """End the pause now (False when not paused)."""
        if not self.paused:
            return False
        self.pauses[-1][1] = self.clock()
        return True

    def _kept(self, topic: str, t_ns) -> np.ndarray:
        t = np.asarray(t_ns, dtype=np.float64)
        keep = np.ones(t.shape, dtype=bool)
        if topic != TF_STATIC_TOPIC:
            for start, end in self.pauses:
                keep &= ~((t >= start) & (t < end))
        return keep

    def write_message(self, topic: str, data: bytes, log_time_ns: int, message_encoding: str,
                      schema: ChannelSchema) -> None:
        if self.pauses and not self._kept(topic, [log_time_ns])[0]:
            self.dropped += 1
            return
        self.sink.write_message(topic, data, log_time_ns, message_encoding, schema)

    def write_messages(self, topic: str, datas, log_times_ns, message_encoding: str, schema: ChannelSchema) -> None:
        if self.pauses:
            keep = self._kept(topic, log_times_ns)
            if not keep.all():
                self.dropped += int((~keep).sum())
                datas = [d for d, k in zip(datas, keep) if k]
                log_times_ns = [t for t, k in zip(log_times_ns, keep) if k]
                if not datas:
                    return
        write_messages = getattr(self.sink, "write_messages", None)
        if write_messages is not None:
            write_messages(topic, datas, log_times_ns, message_encoding, schema)
        else:
            for data, t in zip(datas, log_times_ns):
                self.sink.write_message(topic, data, t, message_encoding, schema)

    def __getattr__(self, name: str):
        return getattr(self.sink, name)


def write_to_sinks(sinks, topic: str, datas: list[bytes], log_times_ns: Sequence[int], message_encoding: str,
                   schema: ChannelSchema) -> None:
    """The messages ``datas`` of ``topic`` at ``log_times_ns`` (ints) to every sink: in one call to a sink that
    takes several (``write_messages``: one take of a recording's lock, not one per message), else one by one."""
    for sink in sinks:
        many = getattr(sink, "write_messages", None)
        if many is not None:
            many(topic, datas, log_times_ns, message_encoding, schema)
        else:
            for data, t in zip(datas, log_times_ns):
                sink.write_message(topic, data, t, message_encoding, schema)


def log_times_ns(host_s: np.ndarray, offset_ns: int) -> np.ndarray:
    """Host times (s) to log times (ns since the epoch): ``round(host_s · 1e9) + offset_ns`` (int64)."""
    return np.rint(np.asarray(host_s, dtype=np.float64) * 1e9).astype(np.int64) + int(offset_ns)


class RigChannels:
    """Encodes a rig's standard channels and writes them to ``sinks``.

    ``mag_units`` overrides the magnetometer unit of a sensor (sensor id -> unit), for a device whose samples say
    ``au`` but a recording that knows better (the bundled BROAD logs carry µT). A sensor whose unit has no value
    in tesla (``au``) gets no ``/mag/`` channel; :attr:`notes` says so, once. :attr:`counts` counts the messages
    written per topic.
    """

    def __init__(self, rig: Rig, sinks: Sequence[MessageSink], mag_units: Mapping[str, str] | None = None) -> None:
        self.rig = rig
        self.sinks = list(sinks)
        self.frames = rig_frames(rig)
        self.mag_units = dict(mag_units or {})
        self._imu = {s: ImuEncoder(self.frames.sensor[s]) for s in rig.sensors}
        self._mag = {s: MagneticFieldEncoder(self.frames.sensor[s]) for s in rig.sensors}
        self._tf = TfEncoder([(self.frames.parent[b], self.frames.body[b]) for b in self.frames.moving])
        self._static = TfEncoder([(t.parent, t.child) for t in self.frames.static])
        self._static_written = False
        self.counts: dict[str, int] = {}
        self.notes: list[str] = []
        self._noted: set[str] = set()

    def topics(self) -> list[tuple[str, str, ChannelSchema]]:
        """``(topic, message_encoding, schema)`` of the channels known before any sample: each sensor's Imu,
        ``/tf`` and ``/tf_static`` where the rig has such frames (a magnetometer's channel waits for its unit)."""
        out = [(IMU_TOPIC_PREFIX + s.strip("/"), CDR, IMU_SCHEMA) for s in self.rig.sensors]
        if self.frames.moving:
            out.append((TF_TOPIC, CDR, TF_SCHEMA))
        if self.frames.static:
            out.append((TF_STATIC_TOPIC, CDR, TF_SCHEMA))
        return out

    def _write_many(self, topic: str, datas: list[bytes], t_ns: list[int], schema: ChannelSchema) -> None:
        """The messages ``datas`` of ``topic`` at log times ``t_ns`` (ints) to every sink (:func:`write_to_sinks`),
        counted."""
        if not datas:
            return
        write_to_sinks(self.sinks, topic, datas, t_ns, CDR, schema)
        self.counts[topic] = self.counts.get(topic, 0) + len(datas)

    def write_static(self, t_ns: int) -> None:
        """The fixed transforms on ``/tf_static``, once (later calls do nothing)."""
        if self._static_written or not self.frames.static:
            return
        self._static_written = True
        static = self.frames.static
        data = self._static.encode(t_ns, [t.translation_m for t in static], [t.q_parent_child for t in static])
        self._write_many(TF_STATIC_TOPIC, [data], [t_ns], TF_SCHEMA)

    def write_samples(self, sensor: str, t_ns: np.ndarray, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray | None,
                      mag: np.ndarray | None, mag_unit: str, q_ref_sensor: np.ndarray) -> None:
        """One ``Imu`` message per sample of ``sensor`` (and a ``MagneticField`` where there is a field in a unit
        of tesla): stamps ``t_ns`` (N,) int, gyro (N, 3) rad/s, accel (N, 3) m/s² or None, mag (N, 3) in
        ``mag_unit`` or None, the estimate ``q_ref_sensor`` (N, 4), NaN rows where there is none. Each of gyro,
        accel and mag may also be a list of N rows (tuples, as samples hold them; None for a sample without
        accel or mag), which the live stream passes without making arrays of them."""
        if not len(t_ns):
            return
        self.write_static(int(t_ns[0]))
        imu, topic = self._imu[sensor], IMU_TOPIC_PREFIX + sensor.strip("/")
        times = np.asarray(t_ns, dtype=np.int64).tolist()
        self._write_many(topic, imu.encode_many(t_ns, q_ref_sensor, gyro_rad_s, accel_m_s2), times, IMU_SCHEMA)
        if mag is None:
            return
        unit = self.mag_units.get(sensor, mag_unit)
        scale = TESLA_PER_UNIT.get(unit)
        if scale is None:
            if sensor not in self._noted:
                self._noted.add(sensor)
                self.notes.append(f"sensor {sensor}: magnetometer in {unit or 'no unit'!r}, which has no value in "
                                  f"tesla: no {MAG_TOPIC_PREFIX}{sensor} channel (the field stays in the samples)")
            return
        encoder, topic = self._mag[sensor], MAG_TOPIC_PREFIX + sensor.strip("/")
        if not isinstance(mag, np.ndarray):
            mag = [_NAN3 if m is None else m for m in mag]
        field_t = np.asarray(mag, dtype=np.float64) * scale
        finite = np.all(np.isfinite(field_t), axis=1)
        kept_ns = np.asarray(t_ns, dtype=np.int64)[finite]
        self._write_many(topic, encoder.encode_many(kept_ns, field_t[finite]), kept_ns.tolist(), MAGNETIC_FIELD_SCHEMA)

    def write_poses(self, q_ref_body: Mapping[str, np.ndarray], t_ns: np.ndarray) -> None:
        """One ``TFMessage`` on ``/tf`` per pose: each sensor-driven body's orientation ``q_ref_body`` (K, 4)
        as a transform in its parent frame, at stamps ``t_ns`` (K,)."""
        if not len(t_ns) or not self.frames.moving:
            return
        self.write_static(int(t_ns[0]))
        translations, rotations = moving_transforms(self.rig, self.frames, q_ref_body)
        self._write_many(TF_TOPIC, self._tf.encode_many(t_ns, translations, rotations), t_ns.tolist(), TF_SCHEMA)


def _identity(t):
    return t


_NO_ESTIMATE = (math.nan,) * 4
_INT64_MIN = int(np.iinfo(np.int64).min)
_NAN3 = (math.nan,) * 3


class StreamRecorder:
    """A :class:`RigStream` whose every step also writes the standard channels of what it completed.

    Parameters
    ----------
    rig, sources, params, setups, to_host : as :class:`RigStream` (the stream is :attr:`stream`, which hands
        over the samples it gives orientations: ``hand_over``).
    channels : where the messages go (:class:`RigChannels`).
    log_offset_ns : host monotonic time (s) -> log time: ``round(t · 1e9) + log_offset_ns`` (a
        :class:`imurig.drivers.recording.RecordingWriter`'s ``clock_offset_ns``).

    Each sample's orientation is the one its sensor's estimator gave it, handed over with the sample by the
    stream (``RigStream.new_samples``); a sample the stream dropped (out of order, not finite) gets an Imu message
    without an estimate, with the samples of the next step that has orientations. Samples still waiting for their
    orientation when :meth:`close` is called (the stream learns the sample rate from the first steps) are written
    without one.
    """

    def __init__(self, rig: Rig, sources: Mapping, params: StreamParams, channels: RigChannels, log_offset_ns: int,
                 setups: Mapping[str, SensorSetup] | None = None, to_host: Mapping[str, Callable] | None = None):
        self.stream = RigStream(rig, sources, params, setups, to_host, hand_over=True)
        self._sensors = [s for s in sources if s in self.stream.sensors]     # the order the messages are written in
        self.channels = channels
        self.log_offset_ns = int(log_offset_ns)
        self.to_host = dict(to_host) if to_host is not None else {
            s: (src.clock_map.to_host if hasattr(src, "clock_map") else _identity) for s, src in sources.items()}
        self._last_ns: dict[str, int] = {}

    def _stamps(self, sensor: str, *times) -> list[np.ndarray]:
        """Log times (ns) of arrays of device times of ``sensor``, mapped in one call (the live clock map moves
        while the reader thread runs: one call reads it once, so samples and poses of a step agree)."""
        lengths = [len(t) for t in times]
        if len(times) == 2 and not lengths[1] and isinstance(times[0], np.ndarray):   # samples only (no poses)
            t_s = times[0].astype(np.float64, copy=False)
        else:
            t_s = np.concatenate([np.asarray(t, dtype=np.float64) for t in times])
        host = np.asarray(self.to_host[sensor](t_s), dtype=np.float64)
        if not np.isfinite(host).all():              # a clock map that has not seen a read yet: now
            host = np.where(np.isfinite(host), host, time.monotonic())
        ns = log_times_ns(host, self.log_offset_ns)
        out, a = [], 0
        for n in lengths:
            out.append(ns[a:a + n])
            a += n
        return out

    def _monotonic(self, key: str, t_ns: np.ndarray) -> np.ndarray:
        """``t_ns`` never before the last stamps of the same ``key``: the live clock map drops at once to a lower
        offset, and a time line that stepped back would reorder a viewer's messages."""
        if not len(t_ns):
            return t_ns
        out = np.maximum.accumulate(np.maximum(t_ns, self._last_ns.get(key, _INT64_MIN)))
        self._last_ns[key] = int(out[-1])
        return out

    def step(self) -> PoseFrame:
        """:meth:`RigStream.step`, writing the samples and poses it completed; returns its frame."""
        frame = self.stream.step()
        lead, single = self.stream.lead, self.stream.single
        for sensor in self._sensors:
            handed = self.stream.new_samples.get(sensor)
            samples, estimates = (handed.samples, handed.q_ref_sensor) if handed is not None else ([], None)
            block = handed.block if handed is not None else None
            poses_here = single and sensor == lead and len(frame)
            if not samples and block is None and not poses_here:
                continue
            times = block.t_s if block is not None else [s.t_s for s in samples]
            sample_ns, pose_ns = self._stamps(sensor, times, frame.t_s if poses_here else [])
            if block is not None:
                self._write_block(sensor, block, estimates, sample_ns)
            else:
                self._write_samples(sensor, samples, estimates, sample_ns)
            if poses_here:
                self.channels.write_poses(frame.q_ref_body, self._monotonic("/tf", pose_ns))
        if len(frame) and not single:                   # several sensors: the poses are on the host time line
            self.channels.write_poses(frame.q_ref_body, log_times_ns(frame.t_s, self.log_offset_ns))
        return frame

    def _write_samples(self, sensor: str, samples: list[Sample], estimates, t_ns: np.ndarray) -> None:
        if not samples:
            return
        n = len(samples)
        accel = [s.accel_m_s2 for s in samples]
        mag = [s.mag for s in samples]
        self.channels.write_samples(
            sensor, self._monotonic(sensor, t_ns), [s.gyro_rad_s for s in samples],
            None if all(a is None for a in accel) else accel, None if all(m is None for m in mag) else mag,
            next((s.mag_unit for s in samples if s.mag is not None), ""), np.asarray(estimates).reshape(n, 4))

    def _write_block(self, sensor: str, block: SampleBlock, estimates, t_ns: np.ndarray) -> None:
        """:meth:`_write_samples` of samples drained as one block (no per-sample lists)."""
        if not len(block):
            return
        self.channels.write_samples(sensor, self._monotonic(sensor, t_ns), block.gyro_rad_s, block.accel_m_s2,
                                    block.mag, block.mag_unit, np.asarray(estimates).reshape(len(block), 4))

    def close(self) -> None:
        """Write the samples still waiting for an orientation, without one."""
        rests = self.stream.take_rest()
        for sensor in self._sensors:
            rest = rests[sensor]
            if rest and isinstance(rest[0], SampleBlock):
                block = concat_blocks(rest)
                (t_ns,) = self._stamps(sensor, block.t_s)
                self._write_block(sensor, block, np.full((len(block), 4), np.nan), t_ns)
            elif rest:
                (t_ns,) = self._stamps(sensor, [s.t_s for s in rest])
                self._write_samples(sensor, rest, [_NO_ESTIMATE] * len(rest), t_ns)


def write_batch(channels: RigChannels, blocks: Mapping[str, SampleBlock], params: StreamParams,
                to_host: Mapping[str, Callable], log_offset_ns: int,
                setups: Mapping[str, SensorSetup] | None = None) -> PoseFrame:
    """The standard channels of whole sample blocks (rig sensor id -> block, e.g. a recording's channels decoded):
    each sensor's orientations by :func:`imurig.rig.stream.rig_sensor_batches` (as the stream starts them), the
    rig's poses by :func:`imurig.rig.stream.pose_batch` from those same orientations, with the same setups
    (default: each block's own rate, as a replay runs it). ``to_host`` maps each sensor's device times to host
    times (s), ``log_offset_ns`` those to log times.
    Returns the poses written."""
    rig = channels.rig
    setups = dict(setups) if setups is not None else {
        s: SensorSetup(rate_hz=block_rate_hz(blocks[s], params.estimator)) for s in rig.sensors}
    batches = rig_sensor_batches(rig, blocks, params, setups)      # once, for the Imu messages and the poses
    for s in rig.sensors:
        # the Imu and MagneticField messages carry the samples the estimator took: corrected as rig_sensor_batches
        # corrects them (the rig file's [sensor.ID] table, or the setup's calibration)
        block = calibrated_block(blocks[s], rig_setup(rig, s, params, setups.get(s, SensorSetup())).calibration)
        rows, kept = batches[s]
        q = np.full((len(block), 4), np.nan)
        q[kept] = rows.q_ref_sensor
        t_ns = log_times_ns(to_host[s](block.t_s), log_offset_ns)
        channels.write_samples(s, t_ns, block.gyro_rad_s, block.accel_m_s2, block.mag, block.mag_unit, q)
    frame = pose_batch(rig, blocks, params, setups, to_host if len(rig.sensors) > 1 else None, batches=batches)
    host = frame.t_s if len(rig.sensors) > 1 else to_host[rig.sensors[0]](frame.t_s)
    channels.write_poses(frame.q_ref_body, log_times_ns(host, log_offset_ns))
    return frame


__all__ = ["CDR", "IMU_TOPIC_PREFIX", "MAG_TOPIC_PREFIX", "TF_STATIC_TOPIC", "TF_TOPIC", "MessageList",
           "MessageSink", "RigChannels", "StreamRecorder", "is_standard_topic", "log_times_ns", "write_batch"]
