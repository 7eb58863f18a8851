# Paper experiment 1: bound learned alone over the whole command range.
name: bound
description: Bound (front pair, hind pair), hierarchical controller, paper values.
gaits:
  bound:
    phase: [pi, pi, 0, 0]   # FR, FL, RR, RL
