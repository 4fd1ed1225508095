"""Any IMU input file as one :class:`SampleBlock`: a recording, a raw byte capture, a samples CSV, a BROAD trial.

The kind is read from the file's contents, not its name: the MCAP magic (a recording), the HDF5 signature (a BROAD
trial), a first line naming ``t,gx,gy,gz`` (a samples CSV); anything else is a raw byte capture, which does not
say its protocol. The ``protocol`` parameter only concerns the bytes (a raw capture, or a recording's channel);
the other kinds ignore it, so that one call can serve a folder of mixed files. The one exception is
``protocol="csv"``: a text file with a ``t,gx,gy,gz`` header is then read as raw csv lines (Arduino units, deg/s
by default), not as an SI samples CSV.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from imurig.drivers.broad import is_hdf5, read_broad
from imurig.drivers.capture import Capture, decode_capture, open_capture
from imurig.drivers.detect import detect_protocol, protocol_hint
from imurig.drivers.protocols import PROTOCOLS, make_decoder
from imurig.drivers.recording import is_mcap
from imurig.drivers.sample import SampleBlock, samples_to_block
from imurig.drivers.samples_csv import EXPECTED, is_samples_csv, read_samples_csv
from imurig.errors import InputError

#: file name endings of the kinds that need no protocol (a folder scan looks for these)
FILE_SUFFIXES = (".mcap", ".csv", ".hdf5", ".h5")
#: bytes ``protocol="auto"`` looks at
DETECT_BYTES = 4096
#: the value of ``protocol`` that asks for detection
AUTO = "auto"


def _choices() -> str:
    return f"{', '.join(sorted(PROTOCOLS))}, or {AUTO} to detect it"


def capture_protocol(capture: Capture, protocol: str | None = None) -> tuple[str, str | None]:
    """``(protocol, note)`` for the bytes of ``capture``.

    ``protocol`` None: the one its recording names (:meth:`Recording.protocol_for`); ``"auto"``: detected from
    the first :data:`DETECT_BYTES` bytes (``drivers.detect``), the note says what was found; a name: checked
    against :data:`PROTOCOLS`. Raises :class:`InputError` (``param="protocol"``) naming the file when there is
    no protocol to be had, and saying what to give.
    """
    path = capture.path
    if protocol == AUTO:
        found = detect_protocol(capture.head(DETECT_BYTES))
        if found.protocol is None:
            raise InputError(f"{path}: could not tell the protocol: {found.note}; give protocol "
                             f"(one of {', '.join(sorted(PROTOCOLS))})", param="protocol")
        return found.protocol, f"{path}: detected {found.note}"
    if protocol is None:
        if capture.recording is None:
            raise InputError(f"{path}: which protocol? the capture has no metadata; give protocol ({_choices()})",
                             param="protocol")
        protocol = capture.recording.protocol_for(capture.port)
        if protocol is None:
            raise InputError(f"{path}: which protocol? the recording does not name the protocol of port "
                             f"{capture.port}; give protocol ({_choices()})", param="protocol")
        if protocol not in PROTOCOLS:
            raise InputError(f"{path}: the recording names protocol {protocol!r}, which this imurig does not know; "
                             f"give protocol ({_choices()})", param="protocol")
        return protocol, None
    if protocol not in PROTOCOLS:
        raise InputError(f"unknown protocol {protocol!r}; expected one of {_choices()}", param="protocol")
    return protocol, None


def open_samples(path: str | Path, protocol: str | None = None, port: str | None = None) -> SampleBlock:
    """The IMU samples of ``path``, whatever kind of file it is.

    Parameters
    ----------
    path : an ``.mcap`` recording, a raw byte capture, a samples CSV (``t,gx,gy,gz[,ax,ay,az][,mx,my,mz]``, SI
        units) or a BROAD trial (HDF5).
    protocol : the wire protocol of the bytes: needed for a raw capture; for a recording it overrides the protocol
        the recording names; ``"auto"`` detects it from the first bytes. Ignored for a BROAD trial, and for a
        samples CSV unless it is ``"csv"``, which reads a text file as raw csv lines even when its header looks
        like a samples CSV.
    port : the raw channel of a recording with several ports (``/dev/ttyUSB0``, ``ttyUSB0``).

    Returns a block of gyro-bearing samples (rad/s, sensor frame; s on the device clock where the protocol has
    one). Its ``notes`` say what the loader found: the decoder's health (``DecoderStats.summary``), a detected
    protocol, a recording cut short. Raises :class:`InputError` naming the file and saying what to give: the
    ``port`` when a recording has several (listing them), the ``protocol`` of a raw capture, an unknown file kind.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such IMU file")
    if is_hdf5(path):
        return read_broad(path).block
    if protocol != "csv" and is_samples_csv(path):
        return read_samples_csv(path)              # an explicit csv protocol means raw csv lines (user units)
    if not is_mcap(path) and protocol is None:
        if path.suffix.lower() == ".csv":
            return read_samples_csv(path)          # its own error: which column is missing, what is expected
        raise InputError(f"{path}: not an IMU file imurig reads by itself (a recording .mcap, a samples CSV "
                         f"{EXPECTED}, a BROAD trial .hdf5); for a raw byte capture give protocol ({_choices()})",
                         param="protocol")
    return _decode(open_capture(path, port=port), protocol)


def _decode(capture: Capture, protocol: str | None) -> SampleBlock:
    protocol, detected = capture_protocol(capture, protocol)
    decoder = make_decoder(protocol, sensor_id=capture.port)
    block = samples_to_block(decode_capture(capture, decoder))
    stats = decoder.stats.summary()
    if len(block) < 2:
        hint = protocol_hint(capture.head(DETECT_BYTES), protocol)
        hint = f"; {hint}" if hint else ""
        raise InputError(f"{capture.path}: fewer than 2 gyro samples decoded as {protocol} ({stats}){hint}",
                         param="protocol")
    port = "" if capture.synthetic_times else f" port {capture.port}:"
    notes = [*capture.notes, *([detected] if detected else []),
             f"{capture.path}:{port} {len(block)} gyro samples decoded as {protocol}; {stats}"]
    return replace(block, notes=tuple(notes))
