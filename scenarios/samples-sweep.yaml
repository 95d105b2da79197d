# Error against the number of samples: the paper's field and errors under random attitudes,
# N from 100 to 10 000 (results/README.md reads the outcome).
name: samples-sweep
seed: 1
trials: 5
field:
  geomagnetic: {total: 55000, inclination: 60, declination: 5}
  sources:
    - {kind: dipole, position: [4.4, 1.5, 2.2], moment: [106, 128, 163]}
array: {kind: cross, baseline: 0.5}
motion: {protocol: random, samples: 1080}
estimators: [vmf, ti-casadi, ti-newton]
sweep:
  motion.samples: [100, 300, 1000, 3000, 10000]
