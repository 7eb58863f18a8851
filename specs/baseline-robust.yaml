# Paper experiment 2's end-to-end baseline trained for robustness: the same domain randomisation, pushes
# and sensor noise as specs/multigait-robust.yaml. Everything else is specs/baseline.yaml's.
name: baseline-robust
description: End-to-end single policy (the paper's baseline) under domain randomisation and pushes.
controller: end_to_end
costs:
  leg_phase: {weight: 0}
train: {num_envs: 8192, iterations: 650}
ppo: {schedule: adaptive, learning_rate: 1.0e-3}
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
