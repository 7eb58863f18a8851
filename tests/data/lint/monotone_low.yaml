# The low level's inputs are the robot's state: it cannot be a monotone net.
name: monotone-low
gaits:
  trot: {phase: [pi, 0, 0, pi]}
policy:
  low: {hidden: [64], monotone: decreasing}
