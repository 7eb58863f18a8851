# A 0.03 s CPG period is three 0.01 s control steps.
name: cpg-fast
cpg:
  period: [0.03, 1.0]
gaits:
  trot: {phase: [pi, 0, 0, pi]}
