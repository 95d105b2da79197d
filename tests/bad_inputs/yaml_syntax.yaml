name: x
array: {kind: cross, baseline: 0.5
motion: {protocol: random, samples: 50}
