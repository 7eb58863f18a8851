# Legal, but an end-to-end controller has no leg-phase term for the curriculum to ease.
name: leg-phase-e2e
controller: end_to_end
costs:
  leg_phase: {weight: 0.0, initial_weight: 600}
