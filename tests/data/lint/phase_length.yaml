# The issue's example: three phases for four legs (line 12), and five.
name: phase-length
command:
  velocity: [0.1, 1.5]
bands:
  - {gait: trot, velocity: [0.1, 0.8]}
  - {gait: pace, velocity: [0.8, 1.5]}
gaits:
  pace: {phase: [pi, 0, pi, 0, pi]}
  trot:
    phase:
      - pi
      - 0
      - 0
