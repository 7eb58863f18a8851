# Misspelt and made-up keys.
name: unknown-key
robot:
  kpp: 40
gaits:
  trot: {phase: [pi, 0, 0, pi], speed: 2}
