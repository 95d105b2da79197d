name: recording-with-field
recording: {format: broad, file: broad/01_undisturbed_slow_rotation_A.mat}
field: {geomagnetic: {total: 50000, inclination: 60, declination: 0}}
estimators: [attitude-fit]
