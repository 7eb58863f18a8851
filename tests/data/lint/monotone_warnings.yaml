# Legal, but a rising period line slows the stride as the command rises.
name: monotone-rising
gaits:
  trot: {phase: [pi, 0, 0, pi]}
policy:
  high: {hidden: [64], monotone: increasing}
