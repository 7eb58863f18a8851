# Paper experiment 1: pace learned alone over the whole command range.
name: pace
description: Pace (lateral pairs), hierarchical controller, paper values.
gaits:
  pace:
    phase: [pi, 0, pi, 0]   # FR, FL, RR, RL
# Our design for one GPU: thousands of envs instead of the paper's 100, and a KL-adaptive learning
# rate (rsl_rl's rule) for the larger batches.
train: {num_envs: 8192, iterations: 400}
ppo: {schedule: adaptive, learning_rate: 1.0e-3}
# The CPG policy as multigait's (results/README.md): exploration noise held 1 s so that a period's speed
# shows in the return, its std learnt from 0.2 with a floor of 0.1; c2 on the forward velocity, as the
# paper's code. The cost curriculum over the budget, so k_c ends near 1 as after the paper's 10 000 iterations.
policy:
  high: {hidden: [128], init_std: 0.2, min_std: 0.1, learn_std: true, noise_hold: 20}
costs: {linear_velocity_error: forward}
curriculum: {schedule: budget}
