# One simulated sensor with the paper's Table 2 errors, turned through 1080 random attitudes
# in the geomagnetic field: the per-sensor estimators against the truth (field RMSE, offset
# error), the simulated twin of the BROAD recordings.
name: sensor-random
seed: 1
trials: 20
field:
  geomagnetic: {total: 55000, inclination: 60, declination: 5}   # nT, deg, deg
array: {kind: custom, positions: [[0, 0, 0]]}                    # one sensor at the centre, m
sensor_errors:
  scale: {uniform: [-0.5, 0.5]}              # %
  nonorthogonality: {uniform: [-0.1, 0.1]}   # deg
  offset: {uniform: [-5, 5]}                 # nT
  soft_iron: {uniform: [-0.5, 0.5]}          # %
  hard_iron: {uniform: [-15, 15]}            # nT
  misalignment: {uniform: [-2, 2]}           # deg
  noise_rms: 0.1                             # nT
motion: {protocol: random, samples: 1080}
estimators: [sphere-fit, attitude-fit, scalar-fit]
