# Ranges that are empty or leave physics.
name: randomization-errors
gaits:
  trot: {phase: [pi, 0, 0, pi]}
randomization:
  friction: [1.2, 0.4]
  trunk_mass_scale: [0, 1.2]
  latency: [0, 40]
  pushes: {interval: 0.015, velocity: [0.5, 0.2]}
