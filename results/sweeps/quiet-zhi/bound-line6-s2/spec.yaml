name: bound
description: Bound (front pair, hind pair), hierarchical controller, paper values.
controller: hierarchical
robot:
  model: laikago
  dof: 8
  leg_order: [FR, FL, RR, RL]
  nominal: {hip: 0.0, thigh: 0.5, calf: -1.0}
  base_height: 0.46
  action_scale: 0.6
  kp: 100.0
  kd: 2.0
  torque_limit: {hip: 20.0, thigh: 55.0, calf: 55.0}
  friction: 0.8
timing: {sim_dt: 0.0025, control_dt: 0.01, cpg_dt: 0.05, episode_length: 4.0, command_resample: 2.0}
sim: {njmax: null, nconmax: null}
command:
  velocity: [0.1, 1.5]
cpg:
  period: [0.1, 1.2]
  initial_period: 0.5
  amplitude: relu
  initial_amplitude: 0.5
  amplitude_std: 0.25
  amplitude_min: 0.0
gaits:
  bound:
    phase: [pi, pi, 0.0, 0.0]
    description: ''
bands:
- gait: bound
  velocity: [0.1, 1.5]
transition: {mode: jump, duration: 0.5}
costs:
  angular_velocity: {weight: 120.0, initial_weight: null}
  linear_velocity: {weight: 500.0, initial_weight: null}
  torque: {weight: 0.3, initial_weight: null}
  joint_speed: {weight: 0.02, initial_weight: null}
  foot_vertical_velocity: {weight: 1.0, initial_weight: null}
  foot_clearance: {weight: 15000.0, initial_weight: null, target_height: 0.07}
  foot_slip: {weight: 200.0, initial_weight: null}
  orientation: {weight: 100.0, initial_weight: null}
  smoothness: {weight: 0.5, initial_weight: null}
  leg_phase: {weight: 300.0, initial_weight: null}
  contact_height: 0.03
  angular_kernel_sharpness: 10.0
  linear_kernel_sharpness: [1.0, 30.0]
  linear_velocity_error: forward
  joint_speed_norm: squared
  torque_norm: power
  time_scale: 0.0025
  termination_penalty: 10.0
curriculum: {k_c0: 0.3, k_d: 0.999, schedule: budget, k_c_final: 0.97}
policy:
  low:
    hidden: [128, 128]
    activation: leaky_relu
    init_std: 1.0
    min_std: 0.2
    initial_min_std: null
    min_std_from: 0.0
    min_std_until: 1.0
    learn_std: true
    noise_hold: 1
    std_type: scalar
    init: orthogonal
    monotone: none
  high:
    hidden: [128]
    activation: leaky_relu
    init_std: 0.2
    min_std: 0.02
    initial_min_std: 0.1
    min_std_from: 0.5
    min_std_until: 0.8
    learn_std: true
    noise_hold: 20
    std_type: softplus
    init: orthogonal
    monotone: none
  critic_hidden: null
  low_observes_command: true
ppo: {learning_rate: 0.001, schedule: adaptive, desired_kl: 0.01, epochs: 4, minibatches: 4,
  gamma: 0.996, lam: 0.95, clip: 0.2, value_coef: 0.5, entropy_coef: 0.0, max_grad_norm: 0.5,
  clipped_value_loss: true, obs_clip: 5.0, bounds_loss_coef: 0.0, normalizer_update: act,
  grad_clip: per_network, shuffle: epoch, advantage_norm: rollout}
ppo_high: {bounds_loss_coef: 10}
train:
  num_envs: 8192
  iterations: 400
  rollout_steps: 50
  checkpoint_every: 100
  random_period:
    fraction: 0.5
    until: 1.0
    hold: 1.0
    period: [0.1, 0.6]
    draw: command
    jitter: 0.1
  matmul_precision: highest
seed: 2
randomization:
  friction: null
  trunk_mass_scale: null
  trunk_com_offset: null
  motor_strength: null
  kp_scale: null
  kd_scale: null
  latency: [0, 0]
  observation_noise: {base_height: 0.0, up: 0.0, joint_pos: 0.0, lin_vel: 0.0, ang_vel: 0.0,
    joint_vel: 0.0}
  pushes: null
