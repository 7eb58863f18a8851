# Values of the wrong type; `no` is a YAML boolean.
name: wrong-type
controller: cpg
robot:
  kd: no
timing:
  sim_dt: fast
train:
  num_envs: 12.5
gaits:
  trot: {phase: [pi, 0, 0, pi]}
