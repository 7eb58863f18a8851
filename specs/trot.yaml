# Paper experiment 1: trot learned alone over the whole command range.
name: trot
description: Trot (diagonal pairs), hierarchical controller, paper values.
gaits:
  trot:
    phase: [pi, 0, 0, pi]   # FR, FL, RR, RL
