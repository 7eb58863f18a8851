# Our design: experiment 2 with the smooth transition that the paper left as future work, on multigait's recipe
# with the CPG std floor held at 0.1 (specs/multigait.yaml before quiet-ze; results/experiments.md, "quiet-ze").
name: multigait-smooth
description: As multigait, but each leg's phase offset moves to the new gait's at a bounded rate.
gaits:
  trot:  {phase: [pi, 0, 0, pi]}
  pace:  {phase: [pi, 0, pi, 0]}
  bound: {phase: [pi, pi, 0, 0]}
bands:
  - {gait: trot,  velocity: [0.1, 0.5]}
  - {gait: pace,  velocity: [0.5, 1.0]}
  - {gait: bound, velocity: [1.0, 1.5]}
transition:
  mode: smooth
  duration: 0.5   # seconds to move a phase offset by pi
# Our design for one GPU, the recipe of experiment 1's specs (trot.yaml says why each line is there; the
# evidence is results/experiments.md: quiet-q's recipe beat the paper at every speed on 4 of 5 seeds; with the
# sharper kernel and the CPG std floor below, on 5 of 5, "quiet-zd").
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
# learns its std from 0.2 down to a floor of 0.1 (the paper: white noise, std 0.1 fixed; with a 0.05 floor the
# std collapsed and 1 of 5 seeds missed the paper). The low level observes the command (a departure from the
# paper): it took the bound band's periods off the 0.1 s clamp and 1.5 m/s within 0.05 m/s.
policy:
  high: {hidden: [128], init_std: 0.2, min_std: 0.1, learn_std: true, noise_hold: 20}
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
