# Paper experiment 2 (multigait, jump) trained for robustness: each world draws its own floor friction,
# trunk payload and CoM, motor strength, PD gains and action latency at every reset, is kicked every 3 s
# and senses with noise. Everything else is specs/multigait.yaml's of commit bd36e62, which trained
# results/multigait-robust (tools/sweeps/robust-b.txt trains it on the multigait recipe since).
name: multigait-robust
description: multigait (trot / pace / bound by speed, phase jump) under domain randomisation and pushes.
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
train: {num_envs: 8192, iterations: 470}
ppo: {schedule: adaptive, learning_rate: 1.0e-3}
policy:
  high: {hidden: [128], init_std: 0.2, min_std: 0.05, learn_std: true, noise_hold: 20}
costs: {linear_velocity_error: forward}
# The ranges cover the conditions the controller should survive; latency up to 5 ms (2 physics steps).
randomization:
  friction: [0.4, 1.2]
  trunk_mass_scale: [0.8, 1.3]
  trunk_com_offset: [[-0.03, 0.03], [-0.02, 0.02], [-0.01, 0.01]]
  motor_strength: [0.9, 1.1]
  kp_scale: [0.9, 1.1]
  kd_scale: [0.9, 1.1]
  latency: [0, 2]
  pushes: {interval: 3.0, velocity: [0.0, 0.6]}
  observation_noise: {base_height: 0.005, up: 0.02, joint_pos: 0.01, lin_vel: 0.05, ang_vel: 0.1, joint_vel: 0.5}
