"""``imurig convert REC -o OUT.rrd``: the rig in Rerun, read back with Rerun's own API (``rerun.chunk.RrdReader``)
and checked against imurig's poses: each body's transform over time along the rig's entity tree, the traced
paths as line strips, the ribbons as meshes, the rates as scalars."""
from __future__ import annotations

import numpy as np
import pytest

rr = pytest.importorskip("rerun", reason="rerun-sdk (the rerun extra) writes and reads .rrd files")

from scipy.spatial.transform import Rotation  # noqa: E402

from conftest import ROOT, run_cli  # noqa: E402
from imurig.drivers.recording import RecordingWriter, read_recording  # noqa: E402
from imurig.drivers.sources import open_replay  # noqa: E402
from imurig.rig.channels.writer import log_times_ns  # noqa: E402
from imurig.rig.model import load_rig  # noqa: E402
from imurig.rig.channels.convert import channel_params
from imurig.rig.stream import SensorSetup, block_rate_hz, pose_batch  # noqa: E402

ARM_PAIR = ROOT / "replay_logs" / "arm_pair_xsens.mcap"
ARM_RIG = ROOT / "replay_logs" / "arm_pair.toml"
SECONDS = 12.0


def _rrd_rows(path) -> dict[str, dict]:
    """Entity path -> its columns (component name -> list of rows) and, for temporal chunks, the ``time``
    timeline in ns, as Rerun's own reader gives them; static chunks under ``static``."""
    from rerun.chunk import RrdReader

    out: dict[str, dict] = {}
    import pyarrow as pa

    for chunk in RrdReader(path).stream():
        record = chunk.to_record_batch()
        batch = {name: (col.cast(pa.int64()) if pa.types.is_timestamp(col.type) else col).to_pylist()
                 for name, col in zip(record.schema.names, record.columns)}
        entry = out.setdefault(chunk.entity_path, {"static": {}, "time": [], "columns": {}})
        if chunk.is_static:
            entry["static"].update({k: v for k, v in batch.items() if ":" in k})
            continue
        if "time" not in batch:
            continue
        entry["time"] += batch["time"]
        for k, v in batch.items():
            if ":" in k:
                entry["columns"].setdefault(k, []).extend(v)
    return out


def _matrices(translation, quaternion_xyzw) -> np.ndarray:
    t = np.asarray(translation, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(quaternion_xyzw, dtype=np.float64).reshape(-1, 4)
    out = np.tile(np.eye(4), (max(len(t), len(q)), 1, 1))
    out[:, :3, :3] = Rotation.from_quat(q).as_matrix()
    out[:, :3, 3] = t
    return out


def test_rrd_holds_the_rig_as_imurig_poses_it(tmp_path):
    """12 s of the two-IMU arm log with its rig: the transforms of upper arm and forearm (temporal) and hand
    (static, rigid) composed down the entity tree are imurig's batch poses at every pose time, to float32
    precision (Rerun keeps float32); the traced paths' line strips, joined, are the traced points; each ribbon
    piece has a vertex pair per pose; each sensor's gyro is a scalar series at every sample."""
    rec = read_recording(ARM_PAIR)
    short = tmp_path / "arm12.mcap"
    t0 = min(reads[0][0] for reads in rec.raw.values())
    with RecordingWriter(short, metadata=rec.metadata, flush_thread=False) as w:
        for port, reads in rec.raw.items():
            for t, data in reads:
                if t - t0 < SECONDS * 1e9:
                    w.write_raw_log_time(port, data, t)
        for t, event in rec.events[:2]:
            w.write_event_object(event, t)
    out = tmp_path / "arm.rrd"
    proc = run_cli("convert", str(short), "-o", str(out))
    assert "3 traced paths" in proc.stderr and out.stat().st_size > 100_000

    rig = load_rig(ARM_RIG)
    channels = open_replay(short, {"ttyUSB0": "ttyUSB0", "ttyUSB1": "ttyUSB1"}).channels
    setups = {s: SensorSetup(rate_hz=block_rate_hz(ch.block)) for s, ch in channels.items()}
    frame = pose_batch(rig, {s: ch.block for s, ch in channels.items()}, channel_params(), setups,
                       {s: ch.to_host for s, ch in channels.items()})
    offset = min(read_recording(short).raw[ch.capture.port][0][0] for ch in channels.values())
    t_ns = log_times_ns(frame.t_s, offset)
    rows = _rrd_rows(out)

    world = {}
    for body, path in (("upper_arm", "/world/upper_arm"), ("forearm", "/world/upper_arm/forearm"),
                       ("hand", "/world/upper_arm/forearm/hand")):
        entry = rows[path]
        if body == "hand":
            local = _matrices(entry["static"]["Transform3D:translation"], [[0.0, 0.0, 0.0, 1.0]])
            local = np.repeat(local, len(t_ns), axis=0)
        else:
            np.testing.assert_array_equal(entry["time"], t_ns)
            local = _matrices(entry["columns"]["Transform3D:translation"],
                              entry["columns"]["Transform3D:quaternion"])
        parent = path.rsplit("/", 1)[0]
        world[path] = (world[parent] @ local) if parent in world else local
        np.testing.assert_allclose(world[path], frame.poses[body], atol=2e-6, err_msg=body)
    # sensors and points hang under their bodies, static
    assert rows["/world/upper_arm/ttyUSB0"]["static"]["Transform3D:quaternion"] == [[[0.0, 0.0, 0.0, 1.0]]]
    assert rows["/world/upper_arm/forearm/hand/fingertip"]["static"]["Transform3D:translation"] == \
        [[[0.15000000596046448, 0.0, 0.0]]]
    for point in ("elbow", "wrist", "fingertip"):
        pieces = sorted((k for k in rows if k.startswith(f"/world/paths/{point}/")),
                        key=lambda k: int(k.rsplit("/", 1)[1]))
        strips = [np.array(rows[k]["columns"]["LineStrips3D:strips"][0][0]) for k in pieces]
        joined = np.vstack([strips[0]] + [s[1:] for s in strips[1:]])        # pieces share their end points
        np.testing.assert_allclose(joined, frame.points_m[point], atol=2e-6)
        assert [rows[k]["time"][0] for k in pieces][-1] == t_ns[-1]           # each drawn from its last pose on
        ribbons = [rows[k.replace("/paths/", "/ribbons/")]["columns"]["Mesh3D:vertex_positions"][0]
                   for k in pieces]
        assert [len(v) for v in ribbons] == [2 * len(s) for s in strips]
    for sensor, ch in channels.items():
        gyro = rows[f"/plots/{sensor}/gyro/x"]
        assert len(gyro["time"]) == len(ch.block)
        np.testing.assert_allclose(np.ravel(gyro["columns"]["Scalars:scalars"]), ch.block.gyro_rad_s[:, 0])
    speed = rows["/plots/forearm/speed_rad_s"]
    np.testing.assert_allclose(np.ravel(speed["columns"]["Scalars:scalars"]), frame.speed_rad_s["forearm"])
