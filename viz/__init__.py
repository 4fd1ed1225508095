"""Viz: poses -> pictures. Ribbon geometry (numpy) and the pyvista scene (imported lazily)."""
