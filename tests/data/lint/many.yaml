# Problems in every section: all of them are reported at once.
name: many problems
robot: {kp: -40, kd: 1.0}
timing: {cpg_dt: 0.033}
command: {velocity: [0.1, 1.5]}
gaits:
  trot: {phase: [pi, 0, 0]}
  pace: {phase: [pi, 0, pi, zero]}
bands:
  - {gait: trot, velocity: [0.1, 0.6]}
  - {gait: pace, velocity: [0.5, 1.4]}
  - {gait: bound, velocity: [1.4, 1.5]}
curriculum: {k_d: 1.5}
costs: {leg_phase: {weight: -300}}
