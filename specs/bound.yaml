# Paper experiment 1: bound learned alone over the whole command range.
name: bound
description: Bound (front pair, hind pair), hierarchical controller, paper values.
gaits:
  bound:
    phase: [pi, pi, 0, 0]   # FR, FL, RR, RL
# Our design for one GPU: thousands of envs instead of the paper's 100, and a KL-adaptive learning
# rate (rsl_rl's rule) for the larger batches; everything else is the paper's.
# iterations: about what trained results/bound (its provenance.json); the cost curriculum's k_c
# depends on it (k_c after n iterations: 0.3^(0.999^n)).
train: {num_envs: 8192, iterations: 400}
ppo: {schedule: adaptive, learning_rate: 1.0e-3}
