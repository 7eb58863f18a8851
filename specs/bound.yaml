# Paper experiment 1: bound learned alone over the whole command range.
name: bound
description: Bound (front pair, hind pair), hierarchical controller, paper values.
gaits:
  bound:
    phase: [pi, pi, 0, 0]   # FR, FL, RR, RL
# Our design for one GPU: thousands of envs instead of the paper's 100, and a KL-adaptive learning
# rate (rsl_rl's rule) for the larger batches; issue 23's learner (one learnt action std, gradients clipped
# per network, advantages normalised over the rollout).
train:
  num_envs: 8192
  iterations: 400
  # Half the worlds walk CPG periods drawn around the command's (1 s each): the low level then learns
  # every speed, and the CPG policy's choice follows the command instead of parking at one period. The draws
  # end at 0.6 s: over 0.1-1.0 s their 0.87 s centre at 0.3 m/s, where this low level tracks worst, drew 2 of 4
  # seeds' CPG policies (results/experiments.md, "quiet-zg" and "quiet-zhi").
  random_period: {fraction: 0.5, draw: command, period: [0.1, 0.6]}
ppo: {schedule: adaptive, learning_rate: 1.0e-3, grad_clip: per_network, advantage_norm: rollout}
# trot's CPG bounds loss and command-observing low level
ppo_high: {bounds_loss_coef: 10}
# The CPG policy as multigait's (results/experiments.md): exploration noise held 1 s so that a period's speed
# shows in the return, its std learnt from 0.2 with a floor held at 0.1 for half the budget and moved to 0.02 by
# 80 % (with the floor fixed at 0.1 the bound band parks at the 0.1 s clamp; the 0.2 s range floor used before
# only moved it onto that floor). The low level's thigh amplitude starts at 0.5 with its own quiet noise, so that
# the thighs keep striding instead of dying out.
policy:
  high:
    {hidden: [128], init_std: 0.2, learn_std: true, noise_hold: 20,
     initial_min_std: 0.1, min_std: 0.02, min_std_from: 0.5, min_std_until: 0.8}
  low: {hidden: [128, 128], min_std: 0.2, std_type: scalar}
  low_observes_command: true
cpg: {amplitude_std: 0.25, initial_amplitude: 0.5, period: [0.1, 1.2]}
# c2 on the forward velocity, as the paper's code; c3 prices mechanical power (0.3 x sum |tau qdot|)
# instead of the paper's torque norm, which let power grow to 600-1 000 W at 1.5 m/s. The cost
# curriculum over the budget, so k_c ends near 1 as after the paper's 10 000 iterations. c2's second kernel
# sharpened to 30: with 10 the CPG policy trades 0.3 m/s tracking for c10 at long periods.
costs: {linear_velocity_error: forward, torque_norm: power, torque: {weight: 0.3}, linear_kernel_sharpness: [1, 30]}
curriculum: {schedule: budget}
