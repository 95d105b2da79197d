# MagNav challenge test data (US Air Force / MIT): 100 s of a real airborne vector fluxgate
# (flux_a, nT, 10 Hz) beside a scalar magnetometer (mag_1_c, compensated, nT), as for a
# Tolles-Lawson / scalar calibration. The aircraft turns the fluxgate through a cap of only
# ~30 degrees, so the full 9-parameter magnitude model is not identifiable from it; the
# reduced models (diagonal: 6, scale-offset: 4 unknowns) are compared with it.
# Data: https://github.com/MIT-AI-Accelerator/MagNav.jl (test/test_data/) into <data dir>/magnav/.
name: magnav-fluxgate
trials: 4
recording:
  format: magnav-tl
  file: magnav/test_data_TL.mat
  scalar: mag_1_c         # the reference channel
  holdout_block_s: 10     # s: 10 blocks, every 4th held out
  holdout_every: 4
estimators:
  - scalar-fit
  - {name: scalar-fit, options: {model: diagonal}}
  - {name: scalar-fit, options: {model: scale-offset}}
  - {name: sphere-fit, options: {model: scale-offset}}
