name: bands-gap
gaits:
  trot: {phase: [pi, 0, 0, pi]}
  pace: {phase: [pi, 0, pi, 0]}
bands:
  - gait: trot
    velocity: [0.1, 0.5]
  - gait: pace
    velocity: [0.7, 1.5]
