"""hgait_warp: the batched Laikago simulation (MuJoCo Warp) and the gait kernels that run on it.

Kept light on purpose: importing the package loads neither Warp, MuJoCo nor torch. Import the
modules you need (``hgait_warp.sim``, ``hgait_warp.robot``, ...).
"""
