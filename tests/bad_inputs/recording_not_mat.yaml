name: recording-not-mat
recording: {format: broad, file: broad/not_matlab.txt}
estimators: [attitude-fit]
