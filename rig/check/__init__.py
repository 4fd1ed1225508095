"""The accuracy check: an IMU's (or a whole rig's) orientation against an optical or recorded reference. Reads the
reference (markers, technical frames, orientation files), aligns clocks and frames, and scores with BROAD's metrics."""
