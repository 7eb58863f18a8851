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
# Our design for one GPU: thousands of envs instead of the paper's 100, and a KL-adaptive learning
# rate (rsl_rl's rule) for the larger batches.
# iterations: about what trained results/multigait (its provenance.json); the cost curriculum's k_c
# depends on it (k_c after n iterations: 0.3^(0.999^n)).
train: {num_envs: 8192, iterations: 470}
ppo: {schedule: adaptive, learning_rate: 1.0e-3}
# Our design for the CPG policy: its exploration noise is held
# for 1 s (20 steps), so that the speed a period gives can show in the return, and its std is learnt
# from 0.2 (the paper: white noise, std 0.1 fixed).
policy:
  high: {hidden: [128], init_std: 0.2, min_std: 0.05, learn_std: true, noise_hold: 20}
# c2 scores the forward velocity error |v_x - v_cmd| alone, as the paper's code does (its text: |v - v^|_1
# over x, y, z, under which the reward prefers the shortest period however badly it tracks).
costs: {linear_velocity_error: forward}
