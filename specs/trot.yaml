# Paper experiment 1: trot learned alone over the whole command range.
name: trot
description: Trot (diagonal pairs), hierarchical controller, paper values.
gaits:
  trot:
    phase: [pi, 0, 0, pi]   # FR, FL, RR, RL
# Our design for one GPU: thousands of envs instead of the paper's 100, and a KL-adaptive learning
# rate (rsl_rl's rule) for the larger batches; issue 23's learner (one learnt action std, gradients clipped
# per network, advantages normalised over the rollout).
train:
  num_envs: 8192
  iterations: 400
  # Half the worlds walk CPG periods drawn around the command's (1 s each): the low level then learns
  # every speed, and the CPG policy's choice follows the command instead of parking at one period.
  random_period: {fraction: 0.5, draw: command, period: [0.1, 1.0]}
ppo: {schedule: adaptive, learning_rate: 1.0e-3, grad_clip: per_network, advantage_norm: rollout}
# The bounds loss keeps the CPG policy's mean inside the period's range: at 0.3 m/s it drifted past the
# 1.0 s clamp, where no sample tells it which period pays (results/experiments.md).
ppo_high: {bounds_loss_coef: 10}
# The CPG policy as multigait's (results/experiments.md): exploration noise held 1 s so that a period's speed
# shows in the return, its std learnt from 0.2 with a floor of 0.1. The low level's thigh amplitude
# starts at 0.5 with its own quiet noise, so that the thighs keep striding instead of dying out.
# The low level observes the command (a departure from the paper): with the period alone setting its speed,
# seeds 2-3 walked 0.3 m/s too slowly at the period the CPG policy picked; with it all three seeds beat the
# paper at every speed (results/experiments.md, quiet-o).
policy:
  high: {hidden: [128], init_std: 0.2, min_std: 0.1, learn_std: true, noise_hold: 20}
  low: {hidden: [128, 128], min_std: 0.2, std_type: scalar}
  low_observes_command: true
# The CPG period may reach 1.2 s while the draws keep 0.1-1.0 s: with the clamp at 1.0 s every seed walked
# 0.3 m/s too slowly, with it at 1.2 s each tracks it better (results/experiments.md, quiet-j).
cpg: {amplitude_std: 0.25, initial_amplitude: 0.5, period: [0.1, 1.2]}
# c2 on the forward velocity, as the paper's code; c3 prices mechanical power (0.3 x sum |tau qdot|)
# instead of the paper's torque norm, which let power grow to 600-1 000 W at 1.5 m/s. The cost
# curriculum over the budget, so k_c ends near 1 as after the paper's 10 000 iterations.
costs: {linear_velocity_error: forward, torque_norm: power, torque: {weight: 0.3}}
curriculum: {schedule: budget}
