# Legal, but an end-to-end controller has no CPG policy to constrain.
name: monotone-e2e
controller: end_to_end
policy:
  high: {hidden: [64], monotone: decreasing}
