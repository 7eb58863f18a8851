# diagonal equals trot exactly (modulo 2pi); pairs is trot with every leg shifted by pi.
name: same-phase
gaits:
  trot: {phase: [pi, 0, 0, pi]}
  diagonal: {phase: [-pi, 2pi, 0, 3pi]}
  pairs: {phase: [0, pi, pi, 0]}
bands:
  - {gait: trot, velocity: [0.1, 0.5]}
  - {gait: diagonal, velocity: [0.5, 1.0]}
  - {gait: pairs, velocity: [1.0, 1.5]}
