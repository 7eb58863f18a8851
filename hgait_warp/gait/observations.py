"""Policy observations, written straight into the float32 buffers the policies read (zero-copy).

Robot part (26 with 8 DOF): base height, up axis in the body frame, joint angles, body-frame linear
and angular velocity, joint velocities — read from the simulator's qpos/qvel so it is exact right
after a reset too. Hierarchical low level adds the CPG period and each leg's phase in [0, 1) (and the
one-hot gait code with several gaits; and last the command velocity with ``policy.low_observes_command``);
the end-to-end policy adds the command velocity.
"""

from __future__ import annotations

import warp as wp

from hgait_warp.gait.constants import NUM_LEGS, GaitConstants
from hgait_warp.gait.cpg import TWO_PI, leg_phase_angle


def make_observe_low(k: GaitConstants):
    nj, dt = k.nj, k.control_dt
    hierarchical = k.hierarchical
    num_gaits = k.num_gaits
    one_hot = hierarchical and num_gaits > 1
    cpg_at = k.num_obs_robot
    sees_command = k.low_observes_command
    command_at = k.num_obs_low - 1

    @wp.kernel(enable_backward=False, module="unique")
    def observe_low(
        # Data in:
        qpos_in: wp.array2d(dtype=wp.float32),
        qvel_in: wp.array2d(dtype=wp.float32),
        command_in: wp.array(dtype=wp.float32),
        step_in: wp.array(dtype=wp.int32),
        freq_in: wp.array(dtype=wp.float32),
        psi_in: wp.array(dtype=wp.float32),
        offset_in: wp.array2d(dtype=wp.float32),
        gait_in: wp.array(dtype=wp.int32),
        # Data out:
        obs_out: wp.array2d(dtype=wp.float32),
    ):
        i = wp.tid()
        rot = wp.quat_to_matrix(wp.quat(qpos_in[i, 4], qpos_in[i, 5], qpos_in[i, 6], qpos_in[i, 3]))  # MuJoCo: w first
        rot_t = wp.transpose(rot)
        up = rot_t * wp.vec3(0.0, 0.0, 1.0)
        v_b = rot_t * wp.vec3(qvel_in[i, 0], qvel_in[i, 1], qvel_in[i, 2])  # free-joint linear velocity is world frame
        obs_out[i, 0] = qpos_in[i, 2]
        for c in range(3):
            obs_out[i, 1 + c] = up[c]
            obs_out[i, 4 + nj + c] = v_b[c]
            obs_out[i, 7 + nj + c] = qvel_in[i, 3 + c]  # free-joint angular velocity is body frame
        for j in range(nj):
            obs_out[i, 4 + j] = qpos_in[i, 7 + j]
            obs_out[i, 10 + nj + j] = qvel_in[i, 6 + j]
        if hierarchical:
            obs_out[i, cpg_at] = TWO_PI / freq_in[i]
            for leg in range(NUM_LEGS):
                obs_out[i, cpg_at + 1 + leg] = (
                    leg_phase_angle(freq_in[i], psi_in[i], offset_in[i, leg], step_in[i], dt) / TWO_PI
                )
            if one_hot:
                for g in range(num_gaits):
                    obs_out[i, cpg_at + 1 + NUM_LEGS + g] = wp.where(gait_in[i] == g, 1.0, 0.0)
            if sees_command:
                obs_out[i, command_at] = command_in[i]
        else:
            obs_out[i, cpg_at] = command_in[i]

    return observe_low


def make_observation_noise(k: GaitConstants):
    """Gaussian noise of the spec's per-group spread on the robot part of the low-level observation
    (the CPG part and the command are the controller's own, exact); None when the spec has none.
    ``k.obs_noise_std`` is laid out as ``observe_low`` writes: height, up (3), joint angles (nj), linear
    velocity (3), angular velocity (3), joint velocities (nj)."""
    if not any(s > 0 for s in k.obs_noise_std):
        return None
    from hgait_warp.sim.randomization import stream  # the one keyed PCG stream of the randomisation

    count = len(k.obs_noise_std)
    std = wp.constant(wp.types.vector(count, wp.float32)(*k.obs_noise_std))

    @wp.kernel(enable_backward=False, module="unique")
    def observation_noise(
        # Model:
        noise_seed: int,
        # Data out:
        noise_draws_out: wp.array(dtype=wp.int32),
        obs_out: wp.array2d(dtype=wp.float32),
    ):
        i = wp.tid()
        state = stream(noise_seed, noise_draws_out[i], i)
        noise_draws_out[i] = noise_draws_out[i] + 1
        for c in range(count):
            if std[c] > 0.0:
                obs_out[i, c] = obs_out[i, c] + std[c] * wp.randn(state)

    return observation_noise
