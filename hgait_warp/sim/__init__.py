"""Simulation: the Laikago MJCF, N batched MuJoCo Warp worlds, and the gait env that steps them.

``robot`` builds the model, ``world`` holds the batched worlds and the robot state the gait kernels
read, ``env`` joins them with the gait kernels into the two levels' steps, ``randomization`` the
domain randomisation, ``device`` the Warp/torch device and stream plumbing, ``mujoco_loop`` one robot
in MuJoCo's C engine (sim-to-sim), ``warp_log`` what Warp may print.
"""
