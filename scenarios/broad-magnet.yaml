# BROAD trials 32 and 33: a magnet fixed to the sensor board 1 cm and 2 cm from the IMU, i.e.
# real platform hard and soft iron. The magnet is on the board only in the middle of each
# recording (about 38-96 s in 32, 40-98 s in 33; before and after, |o| < 2 µT); the window
# keeps 45-93 s, inside that phase in both, so that one calibration is asked to explain it.
# Data: https://github.com/dlaidig/broad (data_mat/) into <data dir>/broad/.
name: broad-magnet
trials: 4
recording:
  format: broad
  file: broad/32_disturbed_attached_magnet_1cm.mat
  window_s: [45, 93]      # s from the first sample: the magnet-on phase
  holdout_block_s: 6      # s: 8 blocks in the window, 2 held out per trial
  holdout_every: 4
sweep:
  recording.file: [broad/32_disturbed_attached_magnet_1cm.mat, broad/33_disturbed_attached_magnet_2cm.mat]
estimators: [sphere-fit, "attitude-fit[time_offset=false,gradient=none]", attitude-fit, gyro-fit]
