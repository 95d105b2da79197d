name: recording-not-mat
recording: {format: broad, file: broad/not_a_mat.mat}
estimators: [attitude-fit]
