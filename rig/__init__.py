"""Rig: samples -> orientations -> poses. Posing is here (the rig model, joints, traced paths, the rig stream,
sensor-to-segment calibration, export); ``estimate/`` turns rates into orientation, ``check/`` scores orientation
against a reference, ``channels/`` writes a rig's samples and poses as the standard ROS 2 channels of a recording."""
