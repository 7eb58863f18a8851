# Paper experiment 1: pace learned alone over the whole command range.
name: pace
description: Pace (lateral pairs), hierarchical controller, paper values.
gaits:
  pace:
    phase: [pi, 0, pi, 0]   # FR, FL, RR, RL
