# Infinities and NaN are numbers to YAML, never to a spec.
name: non-finite
robot:
  kp: .inf
cpg:
  initial_period: .nan
gaits:
  trot: {phase: [pi, 0, 0, -.inf]}
