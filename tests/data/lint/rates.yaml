# 0.035 s is not a whole number of 0.01 s control steps.
name: rates
timing:
  control_dt: 0.01
  cpg_dt: 0.035
gaits:
  trot: {phase: [pi, 0, 0, pi]}
