"""imurig: raw IMU byte streams to orientation you can see and trust.

The packages are ``drivers`` (bytes -> samples), ``rig`` (samples -> orientations -> poses) and ``viz``
(poses -> pictures); this package holds what they share (version, errors) and the command line at the edge.
"""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("imurig")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.1.0+src"
