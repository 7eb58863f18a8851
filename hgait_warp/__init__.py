"""hgait_warp: learn quadruped gaits with hierarchical RL on batched MuJoCo Warp worlds.

Three jobs, three subpackages: ``sim`` (the robot and its batched worlds), ``training`` (hierarchical
PPO and the controller it produces), ``analysis`` (evaluation, the paper's measures, reports). The
gait itself (the CPG, the costs, the episode) is ``gait``, compiled into Warp kernels; PPO is ``ppo``.

Kept light on purpose: importing the package loads neither Warp, MuJoCo nor torch.
"""
