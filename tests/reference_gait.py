"""Independent float64 NumPy reference of every gait equation hgait computes.

Written from the paper (shared/paper/paper.tex), its public code's facts
(shared/reference/original-implementation.md) and the contract docs/equations.md; it shares no code
with the Warp kernels (hgait_warp/gait/) and imports nothing from hgait_warp. It reads parameters
from a `gaitspec.GaitSpec` only.

Conventions: every array is batched, batch first (N, ...), float64 (integers for codes, masks and
step counters). Legs are [FR, FL, RR, RL]; joints leg by leg, within a leg (hip,) thigh, calf.

The robot `state` dict (world frame unless `_b`):
    base_height (N,), up_b (N,3) = R^T e_z, lin_vel_w, ang_vel_w, lin_vel_b, ang_vel_b (N,3),
    q, qd, tau (N,nj), foot_pos (N,4,3), foot_vel (N,4,3), foot_contact (N,4) int.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi
N_LEGS = 4
N_TERMS = 10
STATE_KEYS = (
    "base_height",
    "up_b",
    "lin_vel_w",
    "ang_vel_w",
    "lin_vel_b",
    "ang_vel_b",
    "q",
    "qd",
    "tau",
    "foot_pos",
    "foot_vel",
    "foot_contact",
)


def _f64(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


# =========================================================================== angles
def wrap_2pi(x) -> np.ndarray:
    """x modulo 2π, in [0, 2π)."""
    y = np.mod(_f64(x), TWO_PI)
    return np.where(y >= TWO_PI, 0.0, y)


def wrap_pi(x) -> np.ndarray:
    """x wrapped into (−π, π] (the contract's `wrap`)."""
    x = _f64(x)
    return x - TWO_PI * np.ceil((x - math.pi) / TWO_PI)


def angle_error(a, b) -> np.ndarray:
    """|a − b| modulo 2π, in [0, π]: for comparing angles that may be wrapped differently."""
    return np.abs(wrap_pi(_f64(a) - _f64(b)))


# =========================================================================== command and gait selection
def band_index(v, spec) -> np.ndarray:
    """Index of the band (sorted by velocity) holding v: lo_k < v <= hi_k; the lowest band also
    holds v = lo_0. A v outside the command range goes to the nearest end band."""
    edges = np.asarray(spec.band_edges, dtype=np.float64)  # upper edges, sorted
    k = np.searchsorted(edges, _f64(v), side="left")  # number of edges strictly below v
    return np.clip(k, 0, len(edges) - 1).astype(np.int64)


def band_gait_codes(spec) -> np.ndarray:
    """(n_bands,) gait code of each sorted band (index into spec.gait_names)."""
    names = spec.gait_names
    return np.array([names.index(b.gait) for b in spec.sorted_bands], dtype=np.int64)


def phase_table(spec) -> np.ndarray:
    """(n_gaits, 4) phase vector C* of each gait, rows in spec.gait_names order."""
    return np.array([list(spec.gaits[name].phase) for name in spec.gait_names], dtype=np.float64).reshape(-1, 4)


def gait_code(v, spec) -> np.ndarray:
    """(N,) index into spec.gait_names of the gait of v's band."""
    return band_gait_codes(spec)[band_index(v, spec)]


def target_phase(v, spec) -> np.ndarray:
    """(N, 4) C* of the gait of v's band."""
    return phase_table(spec)[gait_code(v, spec)]


def one_hot(code, n: int) -> np.ndarray:
    """(N, n) float one-hot of integer codes."""
    code = np.asarray(code, dtype=np.int64)
    return (code[:, None] == np.arange(n)[None, :]).astype(np.float64)


def resample_due(n, spec) -> np.ndarray:
    """(N,) bool: the command is resampled this step (n mod resample_steps = 0)."""
    return np.asarray(n) % spec.timing.resample_steps == 0


def high_level_due(n, spec) -> np.ndarray:
    """(N,) bool: the high level acts this step (n mod cpg_decimation = 0)."""
    return np.asarray(n) % spec.timing.cpg_decimation == 0


def reset_cpg(v, spec):
    """CPG state at reset: (n, B, ψ, d, code) = (0, 2π/T_init, 0, C*(band(v)), gait code)."""
    v = _f64(v)
    N = v.shape[0]
    B = np.full(N, TWO_PI / spec.cpg.initial_period)
    return np.zeros(N, dtype=np.int64), B, np.zeros(N), target_phase(v, spec), gait_code(v, spec)


# =========================================================================== high level: synchronizer
def clip_period(period_raw, spec) -> np.ndarray:
    """T = clip(a_H, T_lo, T_hi)."""
    lo, hi = spec.cpg.period
    return np.clip(_f64(period_raw), lo, hi)


def synchronize(B, psi, period_raw, n, spec, wrap: bool = True):
    """Paper Algorithm 1 with the period clip, at t = n·Δt:
        T = clip(a_H), B_new = 2π/T, ψ ← ψ + (B − B_new)·t, B ← B_new.
    Returns (B_new, ψ_new); ψ_new is wrapped into [0, 2π) when `wrap`."""
    t = np.asarray(n, dtype=np.float64) * spec.timing.control_dt
    B_new = TWO_PI / clip_period(period_raw, spec)
    psi_new = _f64(psi) + (_f64(B) - B_new) * t
    return B_new, (wrap_2pi(psi_new) if wrap else psi_new)


# =========================================================================== gait transitions
def transition(d, code_old, v, spec, mode: str | None = None):
    """One low-level step of the gait transition (after command resampling).

    jump:   if code' ≠ code: d ← C*_{code'}    (≡ the paper's d += C*_new − C*_old when d = C*_old)
    smooth: d_i ← d_i + clip(wrap(C*_{code',i} − d_i), −r·Δt, r·Δt), r = π / duration, every step.
    Returns (d_new, code_new)."""
    mode = mode or spec.transition.mode
    d = _f64(d)
    code_new = gait_code(v, spec)
    target = phase_table(spec)[code_new]
    if mode == "jump":
        changed = np.asarray(code_old) != code_new
        d_new = np.where(changed[:, None], target, d)
    elif mode == "smooth":
        step = math.pi / spec.transition.duration * spec.timing.control_dt
        d_new = d + np.clip(wrap_pi(target - d), -step, step)
    else:
        raise ValueError(f"unknown transition mode {mode!r}")
    return d_new, code_new


def transition_jump_paper(C, code_old, v, spec):
    """The paper's code literally: at a gait change C += C*_new − C*_old (C = ψ + d)."""
    code_new = gait_code(v, spec)
    table = phase_table(spec)
    changed = (np.asarray(code_old) != code_new)[:, None]
    return np.where(changed, _f64(C) + table[code_new] - table[np.asarray(code_old)], _f64(C)), code_new


# =========================================================================== CPG signal, phase, mask
def leg_phase_angle(B, psi, d, n, control_dt) -> np.ndarray:
    """θ_i = B·t + ψ + d_i, t = n·Δt. (N, 4)."""
    t = np.asarray(n, dtype=np.float64) * control_dt
    return (_f64(B) * t + _f64(psi))[:, None] + _f64(d)


def cpg_signal(theta) -> np.ndarray:
    """CPG_i = sin θ_i."""
    return np.sin(_f64(theta))


def cpg_phase_obs(theta) -> np.ndarray:
    """φ_i = frac(θ_i / 2π) ∈ [0, 1)."""
    x = _f64(theta) / TWO_PI
    f = x - np.floor(x)
    return np.where(f >= 1.0, 0.0, f)


def stance_mask(theta) -> np.ndarray:
    """G_i = 1 (stance) when the CPG signal rises (cos θ_i > 0), else 0 (swing). int (N, 4)."""
    return (np.cos(_f64(theta)) > 0.0).astype(np.int64)


# =========================================================================== joints
def nominal_joints(spec) -> np.ndarray:
    """(nj,) nominal angle q0 of each joint, leg by leg: (hip,) thigh, calf."""
    nom = spec.robot.nominal
    leg = [nom.thigh, nom.calf] if spec.robot.dof == 8 else [nom.hip, nom.thigh, nom.calf]
    return np.array(leg * N_LEGS, dtype=np.float64)


def torque_limits(spec) -> np.ndarray:
    """(nj,) τmax of each joint."""
    lim = spec.robot.torque_limit
    leg = [lim.thigh, lim.calf] if spec.robot.dof == 8 else [lim.hip, lim.thigh, lim.calf]
    return np.array(leg * N_LEGS, dtype=np.float64)


def amplitude(a0, kind: str) -> np.ndarray:
    """A = amp(a_0): relu max(0, x), abs |x|, softplus log(1 + eˣ)."""
    a0 = _f64(a0)
    if kind == "relu":
        return np.maximum(0.0, a0)
    if kind == "abs":
        return np.abs(a0)
    if kind == "softplus":
        return np.logaddexp(0.0, a0)
    raise ValueError(f"unknown amplitude {kind!r}")


def action_dim(spec) -> int:
    """Low-level action size: 5 (8 DOF) or 9 (12 DOF) hierarchical; nj end-to-end."""
    if spec.controller == "end_to_end":
        return spec.robot.dof
    return 5 if spec.robot.dof == 8 else 9


def joint_targets(action, theta, spec) -> np.ndarray:
    """(N, nj) joint targets.
    hierarchical: thigh_i = q0_t + s·A·sin θ_i (A floored at cpg.amplitude_min), calf_i = q0_c + s·a_{1+i}, hip_i = q0_h + s·a_{5+i} (12 DOF);
    end_to_end:   target_j = q0_j + s·a_j."""
    a = _f64(action)
    s = spec.robot.action_scale
    if spec.controller == "end_to_end":
        return nominal_joints(spec)[None, :] + s * a
    nom = spec.robot.nominal
    A = np.maximum(amplitude(a[:, 0], spec.cpg.amplitude), spec.cpg.amplitude_min)
    thigh = nom.thigh + s * A[:, None] * np.sin(_f64(theta))
    calf = nom.calf + s * a[:, 1:5]
    if spec.robot.dof == 8:
        per_leg = np.stack([thigh, calf], axis=2)  # (N, 4, 2)
    else:
        hip = nom.hip + s * a[:, 5:9]
        per_leg = np.stack([hip, thigh, calf], axis=2)  # (N, 4, 3)
    return per_leg.reshape(a.shape[0], -1)


def pd_torque(target, q, qd, spec) -> np.ndarray:
    """τ_j = clip(Kp·(target_j − q_j) − Kd·q̇_j, −τmax_j, τmax_j)."""
    r = spec.robot
    tau = r.kp * (_f64(target) - _f64(q)) - r.kd * _f64(qd)
    lim = torque_limits(spec)[None, :]
    return np.clip(tau, -lim, lim)


# =========================================================================== contact
def contact_measured(foot_contact, foot_z, spec) -> np.ndarray:
    """g_i = 1 when foot i's sphere touches the ground and its centre is below contact_height. int (N, 4)."""
    touching = np.asarray(foot_contact) != 0
    return (touching & (_f64(foot_z) < spec.costs.contact_height)).astype(np.int64)


# =========================================================================== kernels
def kappa(x) -> np.ndarray:
    """κ(x) = 1/(eˣ + 2 + e⁻ˣ) = σ(x)(1 − σ(x)), as e^{−|x|}/(1 + e^{−|x|})² (no overflow)."""
    e = np.exp(-np.abs(_f64(x)))
    return e / ((1.0 + e) * (1.0 + e))


def K_angular(x, a: float = 10.0) -> np.ndarray:
    """K_angular(x) = −κ(a·x)."""
    return -kappa(a * _f64(x))


def K_linear(x, a: tuple[float, float] = (1.0, 10.0)) -> np.ndarray:
    """K_linear(x) = −κ(a₁·x) − κ(a₂·x)."""
    x = _f64(x)
    return -kappa(a[0] * x) - kappa(a[1] * x)


# =========================================================================== costs and rewards
def _norm(x, axis=-1) -> np.ndarray:
    return np.sqrt(np.sum(x * x, axis=axis))


def cost_terms(state, action, prev_action, G, g, v, k_c, spec) -> np.ndarray:
    """(N, 10) c1..c10 exactly as docs/equations.md (every term a cost: c1, c2, c10 ≤ 0, the rest ≥ 0).
    G may be None for an end-to-end controller (c10 = 0 there)."""
    c = spec.costs
    k_c = _f64(k_c)
    w_w = _f64(state["ang_vel_w"])
    v_w = _f64(state["lin_vel_w"])
    fp = _f64(state["foot_pos"])
    fv = _f64(state["foot_vel"])
    g = np.asarray(g).astype(np.float64)
    N = v_w.shape[0]
    v_hat = np.zeros((N, 3))
    v_hat[:, 0] = _f64(v)
    v_xy = _norm(fv[:, :, :2])  # (N, 4)
    swing = 1.0 - g
    e_z = np.array([0.0, 0.0, 1.0])

    c1 = K_angular(k_c * np.sum(w_w * w_w, axis=1), c.angular_kernel_sharpness)
    velocity_error = np.abs(v_w - v_hat)
    if c.linear_velocity_error == "forward":
        velocity_error = velocity_error[:, :1]
    c2 = K_linear(np.sum(velocity_error, axis=1), c.linear_kernel_sharpness)
    qd = _f64(state["qd"])
    tau = _f64(state["tau"])
    c3 = k_c * (np.sum(np.abs(tau * qd), axis=1) if c.torque_norm == "power" else _norm(tau))
    c4 = k_c * np.sum(np.abs(qd) if c.joint_speed_norm == "abs" else qd**2, axis=1)
    c5 = k_c * np.sum(fv[:, :, 2] ** 2, axis=1)
    c6 = k_c * np.sum(swing * np.maximum(0.0, c.foot_clearance.target_height - fp[:, :, 2]) ** 2 * v_xy, axis=1)
    c7 = k_c * np.sum(g * v_xy, axis=1)
    c8 = k_c * _norm(e_z[None, :] - _f64(state["up_b"]))
    c9 = k_c * _norm(_f64(prev_action) - _f64(action))
    if spec.controller == "end_to_end" or G is None:
        c10 = np.zeros(N)
    else:
        G = np.asarray(G).astype(np.float64)
        c10 = -0.25 * np.sum(g * G + (1.0 - g) * (1.0 - G), axis=1)
    return np.stack([c1, c2, c3, c4, c5, c6, c7, c8, c9, c10], axis=1)


def weighted_terms(terms, spec, k_c: float = 1.0) -> np.ndarray:
    """(N, 10) −time_scale·w_m·c_m: each term's contribution to r_low (for logging). A term with an
    initial_weight goes linearly in k_c from it (at k_c0) to its weight (at k_c = 1)."""
    k_c0 = spec.curriculum.k_c0
    w = np.zeros(10)
    for m, name in enumerate(spec.costs.TERMS):
        term = getattr(spec.costs, name)
        w[m] = term.weight
        if term.initial_weight is not None and (name != "leg_phase" or spec.controller == "hierarchical"):
            w[m] += (term.initial_weight - term.weight) * max(0.0, (1.0 - k_c) / (1.0 - k_c0))
    return -spec.costs.time_scale * w[None, :] * _f64(terms)


def reward_low(terms, fell, spec, k_c: float = 1.0) -> np.ndarray:
    """r_low = −time_scale·Σ_m w_m·c_m − termination_penalty·[fell]."""
    fell = np.asarray(fell).astype(np.float64)
    return np.sum(weighted_terms(terms, spec, k_c), axis=1) - spec.costs.termination_penalty * fell


def reward_high(rewards, dones) -> np.ndarray:
    """(N,) Σ r_low over the S sub-steps, up to and including the first sub-step with done."""
    rewards = _f64(rewards)
    dones = np.asarray(dones).astype(np.int64) != 0
    before = np.cumsum(dones, axis=0) - dones  # dones strictly before each sub-step
    return np.sum(np.where(before == 0, rewards, 0.0), axis=0)


# =========================================================================== curriculum, energy
def curriculum(k_c, k_d, iterations: int) -> float:
    """k_c after `iterations` updates k_c ← k_c^{k_d}."""
    k = float(k_c)
    for _ in range(int(iterations)):
        k = k**k_d
    return k


def energy(tau_steps, qd_steps, sim_dt) -> np.ndarray:
    """(N,) E = Σ_steps Σ_j |τ_j·q̇_j|·sim_dt; inputs (S, N, nj), one row per physics step."""
    return np.sum(np.abs(_f64(tau_steps) * _f64(qd_steps)), axis=(0, 2)) * sim_dt


# =========================================================================== observations
def observation_robot(state) -> np.ndarray:
    """(N, 26|34) [p_z, φ_g (3), q (nj), v_b (3), ω_b (3), q̇ (nj)]."""
    return np.concatenate(
        [
            _f64(state["base_height"])[:, None],
            _f64(state["up_b"]),
            _f64(state["q"]),
            _f64(state["lin_vel_b"]),
            _f64(state["ang_vel_b"]),
            _f64(state["qd"]),
        ],
        axis=1,
    )


def observation_low(state, T, phase_obs, code, spec, v=None) -> np.ndarray:
    """Hierarchical low level: robot part, T, φ_0..3, then the one-hot gait code if several gaits, then v
    with ``policy.low_observes_command``."""
    parts = [observation_robot(state), _f64(T).reshape(-1, 1), _f64(phase_obs)]
    n_gaits = len(spec.gait_names)
    if n_gaits > 1:
        parts.append(one_hot(code, n_gaits))
    if spec.policy.low_observes_command:
        parts.append(_f64(v).reshape(-1, 1))
    return np.concatenate(parts, axis=1)


def observation_end_to_end(state, v) -> np.ndarray:
    """End-to-end: robot part, v."""
    return np.concatenate([observation_robot(state), _f64(v).reshape(-1, 1)], axis=1)


def observation_high(v) -> np.ndarray:
    """High level: [v]."""
    return _f64(v).reshape(-1, 1)


def observation_dim(spec) -> int:
    nj = spec.robot.dof
    robot = 1 + 3 + nj + 3 + 3 + nj
    if spec.controller == "end_to_end":
        return robot + 1
    n_gaits = len(spec.gait_names)
    return robot + 1 + 4 + (n_gaits if n_gaits > 1 else 0) + int(spec.policy.low_observes_command)


# =========================================================================== random states
def _rot_from_axis_angle(axis_angle) -> np.ndarray:
    """(N, 3, 3) rotation matrices (Rodrigues)."""
    th = np.linalg.norm(axis_angle, axis=1)
    k = axis_angle / np.maximum(th, 1e-300)[:, None]
    K = np.zeros((axis_angle.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -k[:, 2], k[:, 1]
    K[:, 1, 0], K[:, 1, 2] = k[:, 2], -k[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    return np.eye(3)[None] + s * K + (1.0 - c) * (K @ K)


def random_state(rng: np.random.Generator, N: int, nj: int) -> dict[str, np.ndarray]:
    """Plausible random batched robot state (float64; foot_contact int32).

    The body orientation R is a random yaw times a tilt of up to ~0.5 rad, and the body-frame
    quantities are consistent with it (up_b = Rᵀe_z, v_b = Rᵀv_w, ω_b = Rᵀω_w). Foot heights in
    [0, 0.15] m so that both the clearance branch (z < 0.07) and both contact branches (z < 0.03 or
    not) occur; contacts are random."""
    yaw = rng.uniform(-math.pi, math.pi, N)
    tilt = rng.normal(0.0, 0.2, (N, 2))
    aa = np.concatenate([tilt, np.zeros((N, 1))], axis=1)
    Rz = _rot_from_axis_angle(np.stack([np.zeros(N), np.zeros(N), yaw], axis=1))
    R = Rz @ _rot_from_axis_angle(aa)  # body -> world
    Rt = np.transpose(R, (0, 2, 1))
    lin_vel_w = rng.uniform(-2.0, 2.0, (N, 3))
    ang_vel_w = rng.uniform(-2.0, 2.0, (N, 3))
    foot_pos = np.empty((N, 4, 3))
    foot_pos[:, :, :2] = rng.uniform(-0.6, 0.6, (N, 4, 2))
    foot_pos[:, :, 2] = rng.uniform(0.0, 0.15, (N, 4))
    return {
        "base_height": rng.uniform(0.2, 0.6, N),
        "up_b": R[:, 2, :].copy(),  # third row of R = Rᵀ e_z
        "lin_vel_w": lin_vel_w,
        "ang_vel_w": ang_vel_w,
        "lin_vel_b": np.einsum("nij,nj->ni", Rt, lin_vel_w),
        "ang_vel_b": np.einsum("nij,nj->ni", Rt, ang_vel_w),
        "q": rng.uniform(-1.5, 1.5, (N, nj)),
        "qd": rng.uniform(-2.0, 2.0, (N, nj)),
        "tau": rng.uniform(-55.0, 55.0, (N, nj)),
        "foot_pos": foot_pos,
        "foot_vel": rng.uniform(-2.0, 2.0, (N, 4, 3)),
        "foot_contact": rng.integers(0, 2, (N, 4)).astype(np.int32),
    }
