# Paper experiment 2 baseline: one end-to-end policy outputs all 8 joint targets; no CPG,
# so the leg-phase cost has no schedule and its weight is zero.
name: baseline
description: End-to-end single policy (the paper's baseline), same costs, leg-phase weight 0.
controller: end_to_end
costs:
  leg_phase: {weight: 0}
