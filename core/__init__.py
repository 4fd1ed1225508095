"""imurig: raw IMU byte streams to orientation you can see and trust.

The library is ``imurig.drivers`` (bytes -> samples), ``imurig.rig`` (samples -> orientations -> poses) and
``imurig.viz`` (poses -> pictures); ``imurig.cli`` is the command line at the edge. This package itself holds only
what all of them share, at the bottom of the import graph: the version and the error types (``imurig.errors``).
In the repository the parts are the top folders ``drivers/``, ``rig/``, ``viz/`` and ``cli/``
(``pyproject.toml`` maps them into this namespace).
"""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("imurig")
except PackageNotFoundError:  # not installed (pip install -e . maps the checkout into the namespace)
    __version__ = "0.1.0+src"
