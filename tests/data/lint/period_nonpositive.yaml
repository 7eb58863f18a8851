name: period-nonpositive
cpg:
  period: [0, 1.0]
gaits:
  trot: {phase: [pi, 0, 0, pi]}
