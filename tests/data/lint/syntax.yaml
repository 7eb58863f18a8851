# A flow sequence closed with the wrong bracket.
name: syntax
gaits:
  trot: {phase: [pi, 0, 0, pi}
