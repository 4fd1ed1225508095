"""imurig: raw IMU byte streams to orientation you can see and trust.

The library is ``imurig.drivers`` (bytes -> samples), ``imurig.rig`` (samples -> orientations -> poses) and
``imurig.viz`` (poses -> pictures); ``imurig.cli`` is the command line at the edge. This package itself holds only
what all of them share, at the bottom of the import graph: the version, the error types (``imurig.errors``) and the
quaternion maths (``imurig.quat``).
In the repository the parts are the top folders ``drivers/``, ``rig/``, ``viz/`` and ``cli/``
(``pyproject.toml`` maps them into this namespace).
"""


def __getattr__(name: str):
    # The version is looked up on first use: importing importlib.metadata costs ~80 ms, and every ``imurig``
    # command starts by importing this package, before the command line can catch a Ctrl-C.
    if name != "__version__":
        raise AttributeError(f"module 'imurig' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("imurig")
    except PackageNotFoundError:  # not installed (pip install -e . maps the checkout into the namespace)
        value = "0.1.0+src"
    globals()["__version__"] = value
    return value
