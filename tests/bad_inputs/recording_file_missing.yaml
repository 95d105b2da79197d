name: recording-missing
recording: {format: broad, file: broad/no_such_trial.mat}
estimators: [attitude-fit]
