name: duplicate-key
gaits:
  trot: {phase: [pi, 0, 0, pi]}
robot:
  kp: 40
  kp: 45
