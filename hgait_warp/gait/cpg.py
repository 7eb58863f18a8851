"""The central pattern generator: command and gait selection, the synchronizer, gait transitions,
the CPG signal sin(B·t + C_i) and the joint targets it drives (docs/equations.md).

Per env the CPG is (B, ψ, d_i): frequency, synchronizer phase and gait phase offsets, with the
paper's C_i = ψ + d_i. Each ``make_*`` builds a kernel specialised to one spec's constants.
"""

from __future__ import annotations

import math

import warp as wp

from hgait_warp.gait.constants import NUM_LEGS, GaitConstants

TWO_PI = 2.0 * math.pi


@wp.func
def leg_phase_angle(B: float, psi: float, d: float, n: int, dt: float) -> float:
    """θ = B·n·Δt + ψ + d, wrapped into [0, 2π); float64 inside since B·t reaches hundreds of rad."""
    theta = wp.float64(B) * wp.float64(n) * wp.float64(dt) + wp.float64(psi) + wp.float64(d)
    two_pi = wp.float64(TWO_PI)
    wrapped = wp.float32(theta - two_pi * wp.floor(theta / two_pi))
    return wp.where(wrapped >= TWO_PI, 0.0, wrapped)  # float32 rounding may land on 2π itself


@wp.func
def wrap_pi(x: float) -> float:
    """x wrapped into (−π, π]."""
    return x - TWO_PI * wp.ceil((x - wp.pi) / TWO_PI)


@wp.func
def amplitude(x: float, mode: int) -> float:
    """The CPG amplitude A >= 0 from the policy's raw output."""
    if mode == 0:
        return wp.max(x, 0.0)
    if mode == 1:
        return wp.abs(x)
    return wp.max(x, 0.0) + wp.log(1.0 + wp.exp(-wp.abs(x)))  # stable softplus


def make_select_gait(k: GaitConstants):
    """Reset finished envs' CPG, resample commands on schedule (or take a fixed command where
    ``command_fixed`` >= 0: evaluation), pick the band's gait, move the phase offsets toward it (jump
    or smooth), and write the high-level observation (the command)."""
    num_bands = k.num_bands
    band_hi = wp.constant(wp.types.vector(num_bands, wp.float32)(*k.band_hi))
    band_code = wp.constant(wp.types.vector(num_bands, wp.int32)(*k.band_code))
    table = wp.constant(
        wp.types.matrix((k.num_gaits, NUM_LEGS), wp.float32)(*[p for row in k.phase_table for p in row])
    )
    cmd_lo, cmd_span = k.cmd_lo, k.cmd_hi - k.cmd_lo
    resample_steps = k.resample_steps
    b_init = TWO_PI / k.period_init
    smooth = k.smooth
    max_step = k.phase_rate_step
    na = k.num_actions

    @wp.kernel(enable_backward=False, module="unique")
    def select_gait(
        # Model:
        seed: int,
        # Data in:
        reset_mask_in: wp.array(dtype=wp.int32),
        command_fixed_in: wp.array(dtype=wp.float32),
        # Data out:
        step_out: wp.array(dtype=wp.int32),
        rng_counter_out: wp.array(dtype=wp.int32),
        command_out: wp.array(dtype=wp.float32),
        freq_out: wp.array(dtype=wp.float32),
        psi_out: wp.array(dtype=wp.float32),
        offset_out: wp.array2d(dtype=wp.float32),
        gait_out: wp.array(dtype=wp.int32),
        prev_action_out: wp.array2d(dtype=wp.float32),
        obs_high_out: wp.array2d(dtype=wp.float32),
    ):
        i = wp.tid()
        fresh = reset_mask_in[i] != 0
        if fresh:
            step_out[i] = 0
            freq_out[i] = b_init
            psi_out[i] = 0.0
            for j in range(na):
                prev_action_out[i, j] = 0.0
        if command_fixed_in[i] >= 0.0:
            command_out[i] = command_fixed_in[i]
        elif step_out[i] % resample_steps == 0:
            rng = wp.rand_init(seed, i * 7919 + rng_counter_out[i] * 104729)
            rng_counter_out[i] = rng_counter_out[i] + 1
            command_out[i] = cmd_lo + cmd_span * wp.randf(rng)
        v = command_out[i]
        band = int(0)
        for b in range(num_bands - 1):
            if v > band_hi[b]:
                band = b + 1
        code = band_code[band]
        for leg in range(NUM_LEGS):
            target = table[code, leg]
            if fresh or (not smooth and code != gait_out[i]):
                offset_out[i, leg] = target
            elif smooth:
                offset_out[i, leg] = offset_out[i, leg] + wp.clamp(
                    wrap_pi(target - offset_out[i, leg]), -max_step, max_step
                )
        gait_out[i] = code
        obs_high_out[i, 0] = v

    return select_gait


def make_synchronize(k: GaitConstants):
    """Paper Algorithm 1: the high level's new period T sets B_new = 2π/T and shifts ψ so that every
    leg's CPG signal keeps its value at the current time."""
    t_lo, t_hi, dt = k.period_lo, k.period_hi, k.control_dt

    @wp.kernel(enable_backward=False, module="unique")
    def synchronize(
        # Data in:
        action_high_in: wp.array2d(dtype=wp.float32),
        step_in: wp.array(dtype=wp.int32),
        # Data out:
        freq_out: wp.array(dtype=wp.float32),
        psi_out: wp.array(dtype=wp.float32),
    ):
        i = wp.tid()
        period = wp.clamp(action_high_in[i, 0], t_lo, t_hi)
        b_new = wp.float32(TWO_PI) / period
        t = wp.float64(step_in[i]) * wp.float64(dt)
        shifted = wp.float64(psi_out[i]) + (wp.float64(freq_out[i]) - wp.float64(b_new)) * t
        two_pi = wp.float64(TWO_PI)
        psi_out[i] = wp.float32(shifted - two_pi * wp.floor(shifted / two_pi))
        freq_out[i] = b_new

    return synchronize


def make_joint_targets(k: GaitConstants):
    """Low-level action → joint targets. Hierarchical: thigh = q0 + s·A·sin θ_i (A floored at cpg.amplitude_min),
    calf = q0 + s·a_{1+i}
    (hip = q0 + s·a_{5+i} with 12 DOF); end-to-end: q0 + s·a_j. Also records θ_i and the leg-phase
    mask G_i (stance while the CPG signal rises) that this step's leg-phase cost compares with."""
    nj, scale, dt, mode, amp_min = k.nj, k.action_scale, k.control_dt, k.amplitude, k.amplitude_min
    q0 = wp.constant(wp.types.vector(nj, wp.float32)(*k.q0))
    hierarchical = k.hierarchical
    per_leg = nj // NUM_LEGS  # 2 (thigh, calf) or 3 (hip, thigh, calf)
    thigh = per_leg - 2

    @wp.kernel(enable_backward=False, module="unique")
    def joint_targets(
        # Data in:
        action_in: wp.array2d(dtype=wp.float32),
        step_in: wp.array(dtype=wp.int32),
        freq_in: wp.array(dtype=wp.float32),
        psi_in: wp.array(dtype=wp.float32),
        offset_in: wp.array2d(dtype=wp.float32),
        # Data out:
        theta_out: wp.array2d(dtype=wp.float32),
        stance_out: wp.array2d(dtype=wp.int32),
        targets_out: wp.array2d(dtype=wp.float32),
    ):
        i = wp.tid()
        if hierarchical:
            amp = wp.max(amplitude(action_in[i, 0], mode), amp_min)
            for leg in range(NUM_LEGS):
                th = leg_phase_angle(freq_in[i], psi_in[i], offset_in[i, leg], step_in[i], dt)
                theta_out[i, leg] = th
                stance_out[i, leg] = wp.where(wp.cos(th) > 0.0, 1, 0)
                base = leg * per_leg
                targets_out[i, base + thigh] = q0[base + thigh] + scale * amp * wp.sin(th)
                targets_out[i, base + thigh + 1] = q0[base + thigh + 1] + scale * action_in[i, 1 + leg]
                if per_leg == 3:
                    targets_out[i, base] = q0[base] + scale * action_in[i, 1 + NUM_LEGS + leg]
        else:
            for j in range(nj):
                targets_out[i, j] = q0[j] + scale * action_in[i, j]

    return joint_targets
