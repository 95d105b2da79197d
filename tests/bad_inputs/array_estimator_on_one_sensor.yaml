name: array-estimator-on-one-sensor
field: {geomagnetic: {total: 55000, inclination: 60, declination: 5}}
array: {kind: custom, positions: [[0, 0, 0]]}
motion: {protocol: random, samples: 100}
estimators: [vmf]
