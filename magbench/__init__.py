"""magbench: a benchmark suite for calibrating vector magnetometer arrays.

Data flow: scenario (YAML) -> simulate (field, sensors, array, motion) -> ArrayData ->
estimators -> metrics -> runner -> report / CLI. Units: nT, nT/m, m, deg, A m^2.
"""

__version__ = "0.1.0"
