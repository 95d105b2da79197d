name: geomagnetic
seed: 1
trials: 1
field:
  geomagnetic:
    total: 55000
    inclination: 60
    declination: 5
array:
  kind: cross
  baseline: 0.5
sensor_errors:
  scale:
    uniform:
    - -0.5
    - 0.5
  nonorthogonality:
    uniform:
    - -0.1
    - 0.1
  offset:
    uniform:
    - -5
    - 5
  soft_iron:
    uniform:
    - -0.5
    - 0.5
  hard_iron:
    uniform:
    - -15
    - 15
  misalignment:
    uniform:
    - -2
    - 2
  noise_rms: 0.1
motion:
  protocol: recorded
  path: good.csv
estimators:
- attitude-fit[max_time_offset_s=0]
