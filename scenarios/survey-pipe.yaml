# The paper's detection experiment (Fig. 11): calibrate at the section-3 site, then walk a 5 m
# north-south line over a buried steel pipe (18 cm diameter, 30 cm long).
#
# The pipe as an induced dipole: m = chi_a V B0 / mu0 along the geomagnetic field, with
# V = pi 0.09^2 0.3 = 7.63e-3 m^3, B0 / mu0 = 43.8 A/m and an apparent susceptibility
# chi_a = 2 (a demagnetisation-limited steel body; order of magnitude, remanence ignored):
# |m| = 0.668 A m^2 along (0.0436, 0.498, -0.866) (ENU). Buried 0.5 m, array carried 0.3 m
# above ground: the dipole is 0.8 m below the array centre, under the middle of the line.
name: survey-pipe
seed: 1
trials: 10
compare_with: paper
field:
  geomagnetic: {total: 55000, inclination: 60, declination: 5}
  sources:
    - {kind: dipole, position: [4.4, 1.5, 2.2], moment: [106, 128, 163]}
array: {kind: cross, baseline: 0.5}
motion: {protocol: axis-turns, axes: [-x, -y, -z], samples_per_turn: 360}
estimators: [vmf, ti-casadi, ti-newton]
survey:
  start: [0, -2.5, 0]          # m, ENU: the array centre walks north
  end: [0, 2.5, 0]
  samples: 251                 # 2 cm steps
  sway_deg: 3                  # roll, pitch, yaw sway amplitude of a hand-carried array
  sway_period_m: 1.2
  background_beyond_m: 1.5
  targets:
    - {kind: dipole, position: [0, 0, -0.8], moment: [0.0291, 0.3329, -0.5787]}
