"""Drivers: bytes -> samples. Sans-I/O protocol decoders, the serial transport, recordings and replay."""
