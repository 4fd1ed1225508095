"""Fake motion-capture servers (QTM RT, NatNet) replaying a C3D: for the tests and the bench."""
