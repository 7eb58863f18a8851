"""The numbers a spec bakes into its kernels, gathered once from a validated GaitSpec.

Kernels are Warp closures over these values, so every weight, band edge and phase table entry is a
compile-time constant: two specs that differ in any of them compile to different kernels, and the
same spec compiles once (see ``compiler.py``).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass

from gaitspec import GaitSpec

NUM_LEGS = 4
NUM_TERMS = 10


@dataclass(frozen=True)
class GaitConstants:
    hierarchical: bool
    nj: int  # actuated joints: 8 (hips locked) or 12
    num_actions: int  # low-level (or end-to-end) policy outputs
    # command and bands (sorted by velocity); band b holds lo_b < v <= band_hi[b]
    cmd_lo: float
    cmd_hi: float
    num_bands: int
    band_hi: tuple[float, ...]
    band_code: tuple[int, ...]  # gait code of each band
    num_gaits: int
    phase_table: tuple[tuple[float, float, float, float], ...]  # C* by gait code
    smooth: bool
    phase_rate_step: float  # smooth mode: max change of an offset per low-level step, rad
    # CPG
    period_lo: float
    period_hi: float
    period_init: float
    amplitude: int  # 0 relu, 1 abs, 2 softplus
    amplitude_min: float  # A's floor after the transform
    # timing
    control_dt: float
    sim_dt: float
    cpg_decimation: int
    episode_steps: int
    resample_steps: int
    # action -> joint targets
    q0: tuple[float, ...]  # nominal angle per actuated joint
    action_scale: float
    # costs
    weights: tuple[float, ...]
    weight_ease: tuple[float, ...]  # per term initial_weight - weight, moved out as k_c rises (0: none)
    k_c0: float
    angular_sharpness: float
    linear_sharpness: tuple[float, float]
    linear_forward_only: bool  # c2 on |v_x - v_cmd| alone, not the l1 norm over x, y, z
    joint_speed_abs: bool  # c4 = sum |qd| (the paper's code), not sum qd^2
    torque_power: bool  # c3 = sum |tau * qd| (mechanical power), not ||tau||
    clearance_height: float
    contact_height: float
    time_scale: float
    termination_penalty: float
    # observations
    num_obs_robot: int
    num_obs_low: int
    obs_noise_std: tuple[float, ...] = ()  # per robot observation entry (randomization.observation_noise)
    low_observes_command: bool = False  # the hierarchical low level's last observation is the command

    def weights_at(self, k_c: float) -> tuple[float, ...]:
        """w1..w10 at cost scale k_c (each eased term between its initial weight at k_c0 and its weight at 1)."""
        f = max(0.0, (1.0 - k_c) / (1.0 - self.k_c0))
        return tuple(w + e * f for w, e in zip(self.weights, self.weight_ease))

    def key(self) -> str:
        """Identity of the compiled kernels."""
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]


AMPLITUDE_CODE = {"relu": 0, "abs": 1, "softplus": 2}


def gait_constants(spec: GaitSpec) -> GaitConstants:
    hierarchical = spec.controller == "hierarchical"
    nj = spec.robot.dof
    legs_joints = ("hip", "thigh", "calf") if nj == 12 else ("thigh", "calf")
    q0 = tuple(float(getattr(spec.robot.nominal, j)) for _ in range(NUM_LEGS) for j in legs_joints)
    if hierarchical:
        num_actions = 1 + NUM_LEGS + (NUM_LEGS if nj == 12 else 0)  # A, 4 calves (, 4 hips)
    else:
        num_actions = nj
    names = spec.gait_names
    bands = spec.sorted_bands
    num_gaits = len(names)
    phase_table = tuple(tuple(float(p) for p in spec.gaits[n].phase) for n in names) or ((0.0,) * 4,)
    num_obs_robot = 1 + 3 + nj + 3 + 3 + nj
    if hierarchical:
        num_obs_low = num_obs_robot + 1 + NUM_LEGS + (num_gaits if num_gaits > 1 else 0)
        num_obs_low += 1 if spec.policy.low_observes_command else 0
    else:
        num_obs_low = num_obs_robot + 1  # + command velocity
    t = spec.timing
    c = spec.costs
    noise = spec.randomization.observation_noise
    obs_noise_std = (
        (
            (noise.base_height,)
            + (noise.up,) * 3
            + (noise.joint_pos,) * nj
            + (noise.lin_vel,) * 3
            + (noise.ang_vel,) * 3
            + (noise.joint_vel,) * nj
        )
        if noise.active
        else ()
    )
    return GaitConstants(
        obs_noise_std=tuple(float(x) for x in obs_noise_std),
        hierarchical=hierarchical,
        nj=nj,
        num_actions=num_actions,
        cmd_lo=float(spec.command.velocity[0]),
        cmd_hi=float(spec.command.velocity[1]),
        num_bands=max(1, len(bands)),
        band_hi=tuple(float(b.velocity[1]) for b in bands) or (float(spec.command.velocity[1]),),
        band_code=tuple(names.index(b.gait) for b in bands) or (0,),
        num_gaits=max(1, num_gaits),
        phase_table=phase_table,
        smooth=spec.transition.mode == "smooth",
        phase_rate_step=math.pi / spec.transition.duration * t.control_dt,
        period_lo=float(spec.cpg.period[0]),
        period_hi=float(spec.cpg.period[1]),
        period_init=float(spec.cpg.initial_period),
        amplitude=AMPLITUDE_CODE[spec.cpg.amplitude],
        amplitude_min=float(spec.cpg.amplitude_min),
        control_dt=float(t.control_dt),
        sim_dt=float(t.sim_dt),
        cpg_decimation=t.cpg_decimation,
        episode_steps=t.episode_steps,
        resample_steps=t.resample_steps,
        q0=q0,
        action_scale=float(spec.robot.action_scale),
        weights=tuple(float(w) for w in c.weights()),
        # an end-to-end controller has no c10 (the last term) to weigh
        weight_ease=c.weight_ease() if hierarchical else c.weight_ease()[:-1] + (0.0,),
        k_c0=float(spec.curriculum.k_c0),
        angular_sharpness=float(c.angular_kernel_sharpness),
        linear_sharpness=tuple(float(a) for a in c.linear_kernel_sharpness),
        linear_forward_only=c.linear_velocity_error == "forward",
        joint_speed_abs=c.joint_speed_norm == "abs",
        torque_power=c.torque_norm == "power",
        clearance_height=float(c.foot_clearance.target_height),
        contact_height=float(c.contact_height),
        time_scale=float(c.time_scale),
        termination_penalty=float(c.termination_penalty),
        num_obs_robot=num_obs_robot,
        num_obs_low=num_obs_low,
        low_observes_command=hierarchical and spec.policy.low_observes_command,
    )
