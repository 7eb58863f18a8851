# Paper experiment 2 baseline: one end-to-end policy outputs all 8 joint targets; no CPG,
# so the leg-phase cost has no schedule and its weight is zero.
name: baseline
description: End-to-end single policy (the paper's baseline), same costs, leg-phase weight 0.
controller: end_to_end
costs:
  leg_phase: {weight: 0}
# Our design for one GPU: thousands of envs instead of the paper's 100, and a KL-adaptive learning
# rate (rsl_rl's rule) for the larger batches; everything else is the paper's.
# iterations: about what trained results/baseline (its provenance.json); the cost curriculum's k_c
# depends on it (k_c after n iterations: 0.3^(0.999^n)).
train: {num_envs: 8192, iterations: 650}
ppo: {schedule: adaptive, learning_rate: 1.0e-3}
