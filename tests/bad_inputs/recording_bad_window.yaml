name: recording-bad-window
recording: {format: broad, file: broad/01_undisturbed_slow_rotation_A.mat, window_s: [50, 40]}
estimators: [attitude-fit]
