name: negative-weight
costs:
  torque: {weight: -0.5}
  foot_clearance:
    weight: -1.5e4
gaits:
  trot: {phase: [pi, 0, 0, pi]}
