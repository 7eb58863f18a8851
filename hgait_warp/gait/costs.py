"""The paper's ten cost terms c1–c10 (appendix, Eq. 11–20) and the low-level reward.

    r_low = −time_scale · Σ w_m c_m − termination_penalty · [fell]

(A term with an initial_weight moves from it to its weight as the curriculum raises k_c.)

c1, c2 and c10 are ≤ 0 (rewards written as costs), the others ≥ 0; docs/equations.md states each.
The kernel is specialised to one spec: weights, kernel sharpness and heights are constants.
"""

from __future__ import annotations

import warp as wp

from gaitspec.costs import Costs
from hgait_warp.gait.constants import NUM_LEGS, NUM_TERMS, GaitConstants

# c1..c10 in the spec's order, the order of the weights and of the kernel's terms
TERM_NAMES = tuple(f"c{m}_{name}" for m, name in enumerate(Costs.TERMS, start=1))


@wp.func
def logistic_kernel(x: float) -> float:
    """κ(x) = 1/(eˣ + 2 + e⁻ˣ), written with e^{−|x|} so it never overflows."""
    e = wp.exp(-wp.abs(x))
    return e / ((1.0 + e) * (1.0 + e))


def make_costs(k: GaitConstants):
    nj, na = k.nj, k.num_actions
    w = wp.constant(wp.types.vector(NUM_TERMS, wp.float32)(*k.weights))
    a_ang = k.angular_sharpness
    a_lin1, a_lin2 = k.linear_sharpness
    forward_only = k.linear_forward_only
    joint_speed_abs = k.joint_speed_abs
    torque_power = k.torque_power
    h_clear, h_contact = k.clearance_height, k.contact_height
    time_scale, penalty = k.time_scale, k.termination_penalty
    hierarchical = k.hierarchical
    ease = wp.constant(wp.types.vector(NUM_TERMS, wp.float32)(*k.weight_ease))
    eased, k_c0 = any(e != 0.0 for e in k.weight_ease), k.k_c0

    @wp.kernel(enable_backward=False, module="unique")
    def costs(
        # Data in:
        cost_scale_in: wp.array(dtype=wp.float32),
        command_in: wp.array(dtype=wp.float32),
        lin_vel_w_in: wp.array2d(dtype=wp.float32),
        ang_vel_w_in: wp.array2d(dtype=wp.float32),
        up_b_in: wp.array2d(dtype=wp.float32),
        qd_in: wp.array2d(dtype=wp.float32),
        tau_in: wp.array2d(dtype=wp.float32),
        foot_pos_in: wp.array3d(dtype=wp.float32),
        foot_vel_in: wp.array3d(dtype=wp.float32),
        foot_contact_in: wp.array2d(dtype=wp.int32),
        stance_in: wp.array2d(dtype=wp.int32),
        action_in: wp.array2d(dtype=wp.float32),
        prev_action_in: wp.array2d(dtype=wp.float32),
        fell_in: wp.array(dtype=wp.int32),
        # Data out:
        terms_out: wp.array2d(dtype=wp.float32),
        reward_out: wp.array(dtype=wp.float32),
    ):
        i = wp.tid()
        kc = cost_scale_in[0]
        # c1: K_angular(k_c ||ω − ω̂||²), ω̂ = 0
        w2 = (
            ang_vel_w_in[i, 0] * ang_vel_w_in[i, 0]
            + ang_vel_w_in[i, 1] * ang_vel_w_in[i, 1]
            + ang_vel_w_in[i, 2] * ang_vel_w_in[i, 2]
        )
        c1 = -logistic_kernel(a_ang * kc * w2)
        # c2: K_linear(|v − v̂|₁), v̂ = (v_cmd, 0, 0); or of |v_x − v_cmd| alone (costs.linear_velocity_error)
        e1 = wp.abs(lin_vel_w_in[i, 0] - command_in[i])
        if not forward_only:
            e1 += wp.abs(lin_vel_w_in[i, 1]) + wp.abs(lin_vel_w_in[i, 2])
        c2 = -logistic_kernel(a_lin1 * e1) - logistic_kernel(a_lin2 * e1)
        # c3, c4: ||τ|| (or Σ |τ q̇|, costs.torque_norm), Σ q̇² (or Σ |q̇|, costs.joint_speed_norm)
        tau2 = float(0.0)
        power = float(0.0)
        qd2 = float(0.0)
        for j in range(nj):
            tau2 += tau_in[i, j] * tau_in[i, j]
            power += wp.abs(tau_in[i, j] * qd_in[i, j])
            if joint_speed_abs:
                qd2 += wp.abs(qd_in[i, j])
            else:
                qd2 += qd_in[i, j] * qd_in[i, j]
        c3 = kc * wp.sqrt(tau2)
        if torque_power:
            c3 = kc * power
        c4 = kc * qd2
        # c5, c6, c7, c10 over the feet
        c5 = float(0.0)
        c6 = float(0.0)
        c7 = float(0.0)
        matches = float(0.0)
        for leg in range(NUM_LEGS):
            vz = foot_vel_in[i, leg, 2]
            vt = wp.sqrt(
                foot_vel_in[i, leg, 0] * foot_vel_in[i, leg, 0] + foot_vel_in[i, leg, 1] * foot_vel_in[i, leg, 1]
            )
            z = foot_pos_in[i, leg, 2]
            g = foot_contact_in[i, leg] != 0 and z < h_contact
            c5 += vz * vz
            if g:
                c7 += vt
            else:
                gap = wp.max(0.0, h_clear - z)
                c6 += gap * gap * vt
            s = stance_in[i, leg] != 0
            if g == s:
                matches += 1.0
        c5 = kc * c5
        c6 = kc * c6
        c7 = kc * c7
        # c8: ||e_z − φ_g||
        dx = up_b_in[i, 0]
        dy = up_b_in[i, 1]
        dz = 1.0 - up_b_in[i, 2]
        c8 = kc * wp.sqrt(dx * dx + dy * dy + dz * dz)
        # c9: ||a_{t−1} − a_t||
        da2 = float(0.0)
        for j in range(na):
            da = action_in[i, j] - prev_action_in[i, j]
            da2 += da * da
        c9 = kc * wp.sqrt(da2)
        c10 = float(0.0)
        if hierarchical:
            c10 = -0.25 * matches

        terms_out[i, 0] = c1
        terms_out[i, 1] = c2
        terms_out[i, 2] = c3
        terms_out[i, 3] = c4
        terms_out[i, 4] = c5
        terms_out[i, 5] = c6
        terms_out[i, 6] = c7
        terms_out[i, 7] = c8
        terms_out[i, 8] = c9
        terms_out[i, 9] = c10
        total = float(0.0)
        for m in range(NUM_TERMS):
            total += w[m] * terms_out[i, m]
        if eased:  # the eased terms' extra weight, all of it at k_c0, none at k_c = 1
            f = wp.max(0.0, (1.0 - kc) / (1.0 - k_c0))
            for m in range(NUM_TERMS):
                if ease[m] != 0.0:
                    total += ease[m] * f * terms_out[i, m]
        r = -time_scale * total
        if fell_in[i] != 0:
            r -= penalty
        reward_out[i] = r

    return costs
