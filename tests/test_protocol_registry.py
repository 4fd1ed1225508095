"""A protocol is registered once, by the class attributes of its decoder: ``PROTOCOLS``, the detection order and the
serial source's start command all come from there. A decoder class defined here, in no table, appears in all
three."""
from __future__ import annotations

import struct

import pytest

from imurig.drivers.decoder import Decoder
from imurig.drivers.detect import detect_protocol, preference
from imurig.drivers.protocols import PROTOCOLS, make_decoder
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.sample import Sample
from imurig.drivers.serial_source import SerialSource
from imurig.drivers.xsens import GO_TO_MEASUREMENT

HEADER = b"\xc3\x3c"
FRAME = struct.Struct("<2s3f")          # header, gyro rad/s (host time only)
START = b"\x01start\x02"


def _frames(n: int) -> bytes:
    return b"".join(FRAME.pack(HEADER, 0.01 * k, -0.02 * k, 0.5) for k in range(n))


@pytest.fixture
def toy_protocol():
    """A decoder class defined as a new protocol would be: its attributes, nothing else."""

    class ToyDecoder(Decoder):
        protocol = "toy-test"
        detect_preference = 15           # between xsens (10) and vectornav (20)
        start_command = START

        def __init__(self, sensor_id: str = "imu") -> None:
            super().__init__(sensor_id)
            self._buffer = bytearray()

        def feed(self, data: bytes, rx_time_s: float | None = None) -> list[Sample]:
            self.stats.bytes_in += len(data)
            buf = self._buffer
            buf += data
            out = []
            while True:
                start = buf.find(HEADER)
                if start < 0:
                    keep = 1 if buf[-1:] == HEADER[:1] else 0
                    self.stats.bytes_skipped += len(buf) - keep
                    del buf[:len(buf) - keep]
                    break
                self.stats.bytes_skipped += start
                del buf[:start]
                if len(buf) < FRAME.size:
                    break
                _, *gyro = FRAME.unpack_from(buf)
                del buf[:FRAME.size]
                self.stats.frames += 1
                out.append(Sample(self.sensor_id, float("nan") if rx_time_s is None else rx_time_s,
                                  gyro_rad_s=tuple(gyro)))
            self.stats.samples += len(out)
            return out

    try:
        yield ToyDecoder
    finally:
        del PROTOCOLS[ToyDecoder.protocol]


def test_the_registry_holds_the_bundled_protocols_in_detection_order():
    assert preference() == ("xsens", "vectornav", "witmotion", "ximu3", "witmotion-ble", "csv")
    assert PROTOCOLS["xsens"].start_command == GO_TO_MEASUREMENT
    assert all(PROTOCOLS[p].start_command == b"" for p in PROTOCOLS if p != "xsens")


def test_a_new_decoder_class_is_a_protocol_by_its_attributes_alone(toy_protocol):
    assert PROTOCOLS["toy-test"] is toy_protocol
    assert isinstance(make_decoder("toy-test", sensor_id="s"), toy_protocol)
    # detection: tried in its place, and found in its own bytes
    assert preference()[:3] == ("xsens", "toy-test", "vectornav")
    found = detect_protocol(b"\x00\xff" + _frames(50))
    assert found.protocol == "toy-test" and found.frames == 50, found
    # the serial source sends its start command after opening, as it does Xsens GoToMeasurement
    feeder = PtyFeeder([], wait_for_reader=False)
    try:
        with SerialSource(feeder.port_path, 115200, "toy-test", configure=True) as src:
            assert feeder.read_from_reader(timeout_s=2.0) == START
            assert "configure" in [e.kind for e in src.events]
    finally:
        feeder.close()


def test_two_classes_cannot_claim_one_name():
    with pytest.raises(TypeError, match="protocol 'xsens' is already registered by imurig.drivers.xsens"):
        class Impostor(Decoder):      # noqa: F841 - defining it is the test
            protocol = "xsens"

            def feed(self, data, rx_time_s=None):
                return []
    assert PROTOCOLS["xsens"].__module__ == "imurig.drivers.xsens"
