# BROAD trial 28: a small magnet at a fixed place in the room while the sensor moves (rotation
# and translation) near it: a real non-uniform background, which no uniform-field calibration
# can explain. The sensor passes close to the magnet around 35 s and 145 s.
# Data: https://github.com/dlaidig/broad (data_mat/) into <data dir>/broad/.
name: broad-stationary-magnet
trials: 4
recording:
  format: broad
  file: broad/28_disturbed_stationary_magnet_A.mat
  holdout_block_s: 10     # s
  holdout_every: 4
estimators: [sphere-fit, "attitude-fit[time_offset=false,gradient=none]", attitude-fit, gyro-fit]
