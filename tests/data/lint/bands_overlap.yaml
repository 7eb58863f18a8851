name: bands-overlap
gaits:
  trot: {phase: [pi, 0, 0, pi]}
  pace: {phase: [pi, 0, pi, 0]}
bands:
  - {gait: trot, velocity: [0.1, 0.8]}
  - {gait: pace, velocity: [0.6, 1.5]}
