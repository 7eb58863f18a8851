# The bands start below and end above the command range.
name: bands-outside
command: {velocity: [0.2, 1.2]}
gaits:
  trot: {phase: [pi, 0, 0, pi]}
  bound: {phase: [pi, pi, 0, 0]}
bands:
  - {gait: bound, velocity: [0.6, 1.5]}
  - {gait: trot, velocity: [0.0, 0.6]}
