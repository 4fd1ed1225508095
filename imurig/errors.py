"""The one error family of imurig.

Garbage from a device is never raised: decoders count it and resynchronise. These errors are for what a *user*
can fix (a wrong path, key, column or option); the message names the thing and says what to do.
"""


class ImurigError(Exception):
    """A user-facing error: the CLI prints its message (no traceback unless ``--debug``) and exits 1."""


class InputError(ImurigError):
    """A file, port or option that is not what was expected."""

