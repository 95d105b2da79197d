# The attitude recorder lags the magnetometer by 15 ms (a motion-capture or IMU stream on its
# own clock, as in the BROAD recordings): attitude-fit with and without its time offset tau.
# A vehicle manoeuvre at 100 Hz, fluxgate-grade noise (10 nT per axis).
name: attitude-delay
seed: 1
trials: 10
field:
  geomagnetic: {total: 50000, inclination: 60, declination: 5}   # nT, deg, deg
array: {kind: custom, positions: [[0, 0, 0]]}                    # one sensor at the centre, m
sensor_errors:
  scale: {uniform: [-2, 2]}                  # %
  nonorthogonality: {uniform: [-0.5, 0.5]}   # deg
  offset: {uniform: [-50, 50]}               # nT
  soft_iron: {uniform: [-5, 5]}              # %
  hard_iron: {uniform: [-500, 500]}          # nT
  misalignment: {uniform: [-2, 2]}           # deg
  noise_rms: 10                              # nT per axis
motion:
  protocol: vehicle
  samples: 3000
  sample_rate_hz: 100        # Hz: 30 s
  yaw_turns: 2
  pitch_deg: 30              # deg amplitude
  pitch_period_s: 6
  roll_deg: 10               # deg amplitude
  roll_period_s: 4
  attitude_delay_s: 0.015    # s: the recorded attitude at t is the true one at t - 15 ms
estimators: ["attitude-fit[time_offset=false]", attitude-fit]
