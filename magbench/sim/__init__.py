"""Simulation: magnetic field sources, sensor error models, array geometry, motion, the simulator and surveys."""
