"""Rig: samples -> orientations -> poses. Quaternion maths, the integrator, the rig model, alignment, metrics."""
