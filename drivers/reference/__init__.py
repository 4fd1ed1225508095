"""Optical motion-capture streams as sources beside the IMUs: a reference's frames (bodies' poses and labelled
markers, with the mocap's own frame number and time and the host's receive time), read by one module per protocol
(Qualisys QTM's real-time protocol, OptiTrack's NatNet) behind one interface (:mod:`.base`), so that a third one
(VRPN, Vicon) is one more module registered in :data:`.base.SCHEMES`."""
from __future__ import annotations

from imurig.drivers.reference.base import (ReferenceAddress, ReferenceFrame, ReferenceSource, ReferenceStatus,
                                           open_reference, parse_reference_url)

__all__ = ["ReferenceAddress", "ReferenceFrame", "ReferenceSource", "ReferenceStatus", "open_reference",
           "parse_reference_url"]
