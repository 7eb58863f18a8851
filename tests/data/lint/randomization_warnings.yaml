# Domain randomisation that is legal but does not do what it says.
name: randomization-warnings
gaits:
  trot: {phase: [pi, 0, 0, pi]}
randomization:
  friction: [0.9, 1.2]
  latency: [0, 6]
  pushes: {interval: 4.0}
