name: recording-too-many-trials
trials: 5
recording: {format: broad, file: broad/01_undisturbed_slow_rotation_A.mat, holdout_every: 4}
estimators: [attitude-fit]
