"""Simulated hardware (pressure regulator, fiducial camera) for the cctm continuum arm."""
