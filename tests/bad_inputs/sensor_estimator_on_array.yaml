name: sensor-estimator-on-array
field: {geomagnetic: {total: 55000, inclination: 60, declination: 5}}
array: {kind: cross, baseline: 0.5}
motion: {protocol: random, samples: 100}
estimators: [sphere-fit]
