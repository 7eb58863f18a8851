# Legal, but walk is never chosen by any band.
name: unused-gait
gaits:
  trot: {phase: [pi, 0, 0, pi]}
  walk: {phase: [0, pi, 1.5pi, 0.5pi]}
bands:
  - {gait: trot, velocity: [0.1, 1.5]}
