# Paper experiment 1: trot learned alone over the whole command range.
name: trot
description: Trot (diagonal pairs), hierarchical controller, paper values.
gaits:
  trot:
    phase: [pi, 0, 0, pi]   # FR, FL, RR, RL
# Our design for one GPU: thousands of envs instead of the paper's 100, and a KL-adaptive learning
# rate (rsl_rl's rule) for the larger batches; everything else is the paper's.
train: {num_envs: 8192}
ppo: {schedule: adaptive, learning_rate: 1.0e-3}
