"""BROAD benchmark trials (HDF5): IMU samples plus the optical reference, already synchronised and aligned.

Laidig, Caruso, Cereatti, Seel, *BROAD — A Benchmark for Robust Inertial Orientation Estimation*, Data 6(7):72,
2021 (CC BY 4.0). ``opt_quat`` is ``q_ENU_imu`` (scalar first), NaN where tracking was lost.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imurig.drivers.sample import SampleBlock
from imurig.errors import InputError

BROAD_KEYS = ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "opt_pos", "movement")
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


@dataclass(frozen=True)
class BroadTrial:
    """One trial. ``block``: gyro rad/s, accel m/s², mag µT on ``t_s`` (s from 0 at ``rate_hz``).
    ``opt_quat`` (N, 4) ``q_ENU_imu`` with NaN rows; ``opt_pos`` (N, 3) m; ``movement`` (N,) bool."""

    name: str
    rate_hz: float
    block: SampleBlock
    opt_quat: np.ndarray
    opt_pos: np.ndarray
    movement: np.ndarray

    @property
    def t_s(self) -> np.ndarray:
        return self.block.t_s


def is_hdf5(path: str | Path) -> bool:
    """True if ``path`` starts with the HDF5 signature (at offset 0, where h5py writes it)."""
    with open(path, "rb") as f:
        return f.read(len(HDF5_MAGIC)) == HDF5_MAGIC


def is_broad(path: str | Path) -> bool:
    """True if ``path`` is an HDF5 file with the BROAD datasets."""
    path = Path(path)
    if not is_hdf5(path):
        return False
    import h5py

    with h5py.File(path, "r") as f:
        return all(k in f for k in BROAD_KEYS)


def read_broad(path: str | Path) -> BroadTrial:
    """Read a BROAD trial; raises :class:`InputError` naming the file and the missing dataset."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such BROAD file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise InputError(f"{path}: not an HDF5 file ({exc})") from None
    with f:
        missing = [k for k in BROAD_KEYS if k not in f]
        if missing:
            raise InputError(f"{path}: not a BROAD trial, missing dataset(s) {', '.join(missing)}")
        if "sampling_rate" not in f.attrs:
            raise InputError(f"{path}: BROAD trial without the 'sampling_rate' attribute")
        rate_hz = float(f.attrs["sampling_rate"])
        gyr, acc, mag = (np.asarray(f[k], dtype=np.float64) for k in ("imu_gyr", "imu_acc", "imu_mag"))
        opt_quat = np.asarray(f["opt_quat"], dtype=np.float64)
        opt_pos = np.asarray(f["opt_pos"], dtype=np.float64)
        movement = np.asarray(f["movement"], dtype=bool)
    t_s = np.arange(len(gyr)) / rate_hz
    block = SampleBlock(t_s=t_s, gyro_rad_s=gyr, accel_m_s2=acc, mag=mag, mag_unit="uT", sensor_id=path.stem)
    return BroadTrial(path.stem, rate_hz, block, opt_quat, opt_pos, movement)
