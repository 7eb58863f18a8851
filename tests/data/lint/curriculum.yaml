name: curriculum
curriculum:
  k_c0: 0
  k_d: 1.0
gaits:
  trot: {phase: [pi, 0, 0, pi]}
