# BROAD trials 01 (slow) and 06 (fast rotation), no magnetic disturbance: a real IMU
# magnetometer (myon aktos-t, 285.7 Hz) turned by hand under optical motion capture.
# The files are read from the data directory (MAGBENCH_DATA or --data-dir), never copied here;
# download: https://github.com/dlaidig/broad, folder data_mat/, into <data dir>/broad/.
name: broad-rotation
trials: 4                 # 4 hold-out folds: trial k holds out the 10 s blocks with index % 4 == k
recording:
  format: broad
  file: broad/01_undisturbed_slow_rotation_A.mat
  holdout_block_s: 10     # s
  holdout_every: 4
sweep:
  recording.file: [broad/01_undisturbed_slow_rotation_A.mat, broad/06_undisturbed_fast_rotation_A.mat]
estimators: [sphere-fit, "attitude-fit[time_offset=false,gradient=none]", "attitude-fit[gradient=none]", attitude-fit, gyro-fit]
