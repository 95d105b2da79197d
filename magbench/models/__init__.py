"""Measurement models shared by estimators and analysis: tensor and relative calibration, TI
residual and moments, sensor, attitude and full models."""
