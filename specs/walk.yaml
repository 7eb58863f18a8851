# A gait the paper did not train: the four-beat walk its code defines.
name: walk
description: Four-beat walk, hierarchical controller.
command:
  velocity: [0.1, 0.8]
gaits:
  walk:
    phase: [0, pi, 1.5pi, 0.5pi]   # FR, FL, RR, RL
