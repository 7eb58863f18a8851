# A gait the paper did not train: the four-beat walk its code defines.
name: walk
description: Four-beat walk, hierarchical controller.
command:
  velocity: [0.1, 0.8]
gaits:
  walk:
    phase: [0, pi, 1.5pi, 0.5pi]   # FR, FL, RR, RL
# Our design for one GPU: thousands of envs instead of the paper's 100, and a KL-adaptive learning
# rate (rsl_rl's rule) for the larger batches; everything else is the paper's.
train: {num_envs: 8192}
ppo: {schedule: adaptive, learning_rate: 1.0e-3}
