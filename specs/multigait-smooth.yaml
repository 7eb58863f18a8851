# Our design: experiment 2 with the smooth transition that the paper left as future work.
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
# Our design for one GPU: thousands of envs instead of the paper's 100, and a KL-adaptive learning
# rate (rsl_rl's rule) for the larger batches; everything else is the paper's.
# iterations: about what trained results/multigait-smooth (its provenance.json); the cost curriculum's k_c
# depends on it (k_c after n iterations: 0.3^(0.999^n)).
train: {num_envs: 8192, iterations: 510}
ppo: {schedule: adaptive, learning_rate: 1.0e-3}
