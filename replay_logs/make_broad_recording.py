#!/usr/bin/env python3
"""Turn BROAD trials (HDF5) into an imurig MCAP recording of Xsens MTData2 bytes.

The IMU data of a trial (gyro rad/s, accel m/s², mag µT; 285.714 Hz) is encoded as the Xbus messages an Xsens
MTi would send (PacketCounter, SampleTimeFine at 10 kHz ticks, Acceleration, RateOfTurn, MagneticField, float32
big-endian), sent at 460800 baud and received in chunks the way a USB-serial adapter delivers them (every 16 ms,
the FTDI latency timer). So a replay runs the very decoder a live MTi would. The recording also holds the standard
channels that ``imurig convert`` adds (ROS 2 Imu with imurig's orientation, MagneticField, tf2 transforms of a unit
pointer per port; gyro estimator, online bias), so Foxglove, PlotJuggler and Rerun show it as it is. The recording also
holds the standard channels that ``imurig convert`` adds (ROS 2 Imu with imurig's orientation, MagneticField, tf2
transforms of a unit pointer per port; gyro estimator, online bias), so Foxglove, PlotJuggler and Rerun show it
as it is.

    python replay_logs/make_broad_recording.py replay_logs/broad/07_undisturbed_fast_rotation_B.hdf5 \
        replay_logs/broad07_xsens.mcap

Several trials make a recording of several ports (ttyUSB0, ttyUSB1, ...), as ``imurig record`` would write for a
rig: each port has its own device clock (its own SampleTimeFine origin) and its own latency-timer phase.

    python replay_logs/make_broad_recording.py replay_logs/broad/02_undisturbed_slow_rotation_B.hdf5 \
        replay_logs/broad/07_undisturbed_fast_rotation_B.hdf5 replay_logs/arm_pair_xsens.mcap --seconds 60 \
        --rig replay_logs/arm_pair.toml

With ``--rig`` the standard channels follow that rig (its text is kept in the metadata, as ``imurig record --rig``
keeps it, so that ``imurig convert`` finds the same frames).
"""
from __future__ import annotations

import argparse
import struct
import tempfile
from pathlib import Path

import h5py
import numpy as np

from imurig.drivers.recording import RecordingWriter, read_recording, rig_metadata  # noqa: E402
from imurig.rig.channels.convert import pose_recording, write_recording as write_posed  # noqa: E402
from imurig.rig.stream import StreamParams  # noqa: E402
from imurig.drivers.xsens import (XDI_ACCELERATION, XDI_MAGNETIC_FIELD, XDI_PACKET_COUNTER,  # noqa: E402
                           XDI_RATE_OF_TURN, XDI_SAMPLE_TIME_FINE, encode_mtdata2)

LATENCY_TIMER_S = 0.016
BAUD = 460800   # 62-byte messages at 285.7 Hz need 177 kbit/s: a 115200 line could not carry them
PORT = "ttyUSB0"
FIRST_TICKS = 1_000_000           # SampleTimeFine of the first sample of the first port (100 s after power-on)
TICKS_APART = 3_700_000           # each further port's device was switched on 370 s earlier
PHASE_APART_S = 0.0053            # and its adapter's latency timer runs 5.3 ms later


def _stream(trial: Path, seconds: float | None, first_ticks: int) -> tuple[bytes, np.ndarray, float, int]:
    """(bytes, time each byte has arrived (s from the first sample), rate Hz, samples) of one trial."""
    with h5py.File(trial, "r") as f:
        rate_hz = float(f.attrs["sampling_rate"])
        gyr, acc, mag = (np.asarray(f[k], dtype=np.float64) for k in ("imu_gyr", "imu_acc", "imu_mag"))
    n = len(gyr) if seconds is None else min(len(gyr), int(seconds * rate_hz))
    stream, ready_s = encode_stream(gyr[:n], acc[:n], mag[:n], rate_hz, first_ticks)
    return stream, ready_s, rate_hz, n


def encode_stream(gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None, rate_hz: float,
                  first_ticks: int) -> tuple[bytes, np.ndarray]:
    """The MTData2 bytes of one device (gyro rad/s, accel m/s², optional mag (N, 3) at ``rate_hz``) and the time
    each byte has fully arrived (s from the first sample) at :data:`BAUD`."""
    ticks_per_sample = 10_000.0 / rate_hz  # 35.0 for BROAD
    messages = []
    for i in range(len(gyr)):
        items = [
            (XDI_PACKET_COUNTER, struct.pack(">H", i & 0xFFFF)),
            (XDI_SAMPLE_TIME_FINE, struct.pack(">I", int(round(first_ticks + i * ticks_per_sample)) & 0xFFFFFFFF)),
            (XDI_ACCELERATION, struct.pack(">3f", *acc[i])),
            (XDI_RATE_OF_TURN, struct.pack(">3f", *gyr[i])),
        ]
        if mag is not None:
            items.append((XDI_MAGNETIC_FIELD, struct.pack(">3f", *mag[i])))
        messages.append(encode_mtdata2(items))
    # Bytes leave the device as each sample is measured; the host sees what arrived in each latency period.
    stream = bytearray()
    ready_s = []      # time each byte has fully arrived
    for i, msg in enumerate(messages):
        t_start = max(i / rate_hz, ready_s[-1] if ready_s else 0.0)
        byte_s = 10.0 / BAUD
        ready_s.extend(t_start + byte_s * (k + 1) for k in range(len(msg)))
        stream += msg
    return bytes(stream), np.array(ready_s)


def write_recording(output: Path, ports: list[str], streams: list[tuple[bytes, np.ndarray]], metadata: dict,
                    device: str, rig: Path | None = None) -> None:
    """Write the byte streams of several ports (``(bytes, arrival times)`` each, in order) as one recording: each
    port read every latency period, its adapter's timer :data:`PHASE_APART_S` after the previous port's; then the
    standard channels posed as ``imurig convert`` poses them (``rig``, kept in the metadata; default a pointer per
    port)."""
    start_mono_s = 1000.0
    reads = []        # (rx time s, port, bytes), all ports
    for k, (port, (stream, ready)) in enumerate(zip(ports, streams)):
        read_at = LATENCY_TIMER_S + k * PHASE_APART_S
        begin = 0
        while begin < len(stream):
            end = int(np.searchsorted(ready, read_at, side="right"))
            if end > begin:
                reads.append((read_at, port, bytes(stream[begin:end])))
                begin = end
            read_at += LATENCY_TIMER_S
    reads.sort(key=lambda r: r[0])
    metadata = {**metadata, **rig_metadata(rig.as_posix() if rig else None)}
    with tempfile.TemporaryDirectory() as tmp:
        raw_only = Path(tmp) / "raw.mcap"         # what the device sent, then posed as imurig convert poses it
        with RecordingWriter(raw_only, metadata=metadata) as rec:
            for port in ports:
                rec.write_event("open", start_mono_s, port=port, baud=BAUD, protocol="xsens", device=device)
            for t, port, data in reads:
                rec.write_raw(port, data, start_mono_s + t)
            for port in ports:
                rec.write_event("close", start_mono_s + reads[-1][0] + LATENCY_TIMER_S, port=port)
        recording = read_recording(raw_only)
        posed = pose_recording(recording, StreamParams())
        metadata["standard_channels"] = f"estimator gyro, bias auto, rig {posed.rig.name or 'default'}"
        write_posed(output, recording, metadata, posed)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trial", type=Path, nargs="+", help="BROAD trial(s): one port each")
    ap.add_argument("output", type=Path)
    ap.add_argument("--seconds", type=float, default=None, help="only the first S seconds")
    ap.add_argument("--rig", type=Path, default=None, help="rig file of the standard channels (default: pointers)")
    args = ap.parse_args()
    ports = [PORT] if len(args.trial) == 1 else [f"ttyUSB{k}" for k in range(len(args.trial))]
    streams = [_stream(trial, args.seconds, FIRST_TICKS + k * TICKS_APART) for k, trial in enumerate(args.trial)]
    rate_hz = streams[0][2]
    names = ", ".join((f"{p} = " if len(ports) > 1 else "") + f"BROAD trial {t.stem}"
                      for p, t in zip(ports, args.trial))
    metadata = {
        "protocol": ",".join("xsens" for _ in ports),
        "port" if len(ports) == 1 else "ports": ",".join(ports),
        "source": f"{names} (Laidig et al., Data 6(7):72, 2021), CC BY 4.0; IMU data re-encoded as Xsens MTData2 "
                  f"float32 (MagneticField carries BROAD's µT)",
        "sample_rate_hz": f"{rate_hz:.6f}",
        "mag_unit": "uT",         # what the device-normalised MagneticField field really is here: BROAD's µT
        "made_by": "replay_logs/make_broad_recording.py",
        **rig_metadata(args.rig.as_posix() if args.rig else None),
    }
    write_recording(args.output, ports, [(stream, ready) for stream, ready, _, _ in streams], metadata,
                    "BROAD (re-encoded)", args.rig)
    for port, (stream, _, _, n) in zip(ports, streams):
        print(f"{args.output}: {port}: {n} samples, {len(stream)} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
