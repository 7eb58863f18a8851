# Paper experiment 2: trot, pace and bound chosen by the command velocity, f(v) of Eq. (8).
name: multigait
description: Trot below 0.5 m/s, pace to 1.0 m/s, bound above; the paper's phase jump at a band change.
gaits:
  trot:  {phase: [pi, 0, 0, pi]}
  pace:  {phase: [pi, 0, pi, 0]}
  bound: {phase: [pi, pi, 0, 0]}
bands:
  - {gait: trot,  velocity: [0.1, 0.5]}
  - {gait: pace,  velocity: [0.5, 1.0]}
  - {gait: bound, velocity: [1.0, 1.5]}
transition:
  mode: jump
# Our design for one GPU, the recipe of experiment 1's specs (trot.yaml says why each line is there; the
# evidence is results/experiments.md: quiet-q's recipe beat the paper at every speed on 4 of 5 seeds; with the
# sharper kernel and the CPG std floor below, on 5 of 5, "quiet-zd" and "quiet-ze").
# Thousands of envs instead of the paper's 100, a KL-adaptive learning rate (rsl_rl's rule), issue 23's learner.
train:
  num_envs: 8192
  iterations: 470
  # Half the worlds walk CPG periods drawn around the command's: the low level learns every speed first.
  random_period: {fraction: 0.5, draw: command, period: [0.1, 1.0]}
ppo: {schedule: adaptive, learning_rate: 1.0e-3, grad_clip: per_network, advantage_norm: rollout}
# The bounds loss keeps the CPG policy's mean inside the period's range.
ppo_high: {bounds_loss_coef: 10}
# The CPG policy explores with noise held 1 s (20 steps), so that a period's speed shows in the return, and
# learns its std from 0.2 down to a floor (the paper: white noise, std 0.1 fixed). The floor holds at 0.1 for the
# first half of the budget (a 0.05 floor collapsed the std and 1 of 5 seeds missed the paper) and then moves to
# 0.02 by 80 %: under 0.1 of noise the bound band's best mean sits at the 0.1 s clamp, under the narrower one it
# strides at 0.13-0.16 s for about a third less power; narrowing from the start stranded one seed of two. The low
# level observes the command (a departure from the paper): it took the bound band's periods off the 0.1 s clamp
# and 1.5 m/s within 0.05 m/s.
policy:
  high:
    {hidden: [128], init_std: 0.2, learn_std: true, noise_hold: 20,
     initial_min_std: 0.1, min_std: 0.02, min_std_from: 0.5, min_std_until: 0.8}
  low: {hidden: [128, 128], min_std: 0.2, std_type: scalar}
  low_observes_command: true
# Quiet thigh amplitude from 0.5; the period may reach 1.2 s while the draws keep 0.1-1.0 s.
cpg: {amplitude_std: 0.25, initial_amplitude: 0.5, period: [0.1, 1.2]}
# c2 on the forward velocity |v_x - v_cmd|, as the paper's code (its text's x, y, z prefers the shortest period
# however badly it tracks); c3 prices mechanical power (0.3 x sum |tau qdot|); the cost curriculum over the
# budget, so k_c ends near 1 as after the paper's 10 000 iterations. c2's second kernel sharpened to 30 (as
# bound.yaml): the trot and pace bands track within 0.02 m/s.
costs: {linear_velocity_error: forward, torque_norm: power, torque: {weight: 0.3}, linear_kernel_sharpness: [1, 30]}
curriculum: {schedule: budget}
