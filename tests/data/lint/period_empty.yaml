name: period-empty
cpg:
  period: [0.5, 0.2]
gaits:
  trot: {phase: [pi, 0, 0, pi]}
