name: band-gait
gaits:
  trot: {phase: [pi, 0, 0, pi]}
bands:
  - {gait: trot, velocity: [0.1, 0.5]}
  - {gait: gallop, velocity: [0.5, 1.5]}
