"""Tests of the float64 reference itself (tests/reference_gait.py) against hand-computed cases.

Every expected number is worked out in the comments from docs/equations.md with the paper's
defaults: control_dt Δt = 0.01 s, action_scale s = 0.6, nominal thigh 0.5 / calf −1.0,
Kp 40, Kd 1, time_scale 0.0025, weights w = (120, 500, 0.5, 0.02, 1, 1.5e4, 200, 100, 0.5, 300).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from gaitspec import Costs, GaitSpec

try:
    from tests import reference_gait as ref
except ImportError:  # tests/ on sys.path (pytest's rootdir-less import mode)
    import reference_gait as ref

PI = math.pi
SPECS = Path(__file__).resolve().parent.parent / "specs"


def load(name: str, **override) -> GaitSpec:
    data = yaml.safe_load((SPECS / f"{name}.yaml").read_text())
    data.update(override)
    return GaitSpec.model_validate(data)


@pytest.fixture(scope="module")
def trot():
    return load("trot")


@pytest.fixture(scope="module")
def multi():
    return load("multigait")


@pytest.fixture(scope="module")
def smooth():
    return load("multigait-smooth")


def zero_state(N: int, nj: int = 8) -> dict[str, np.ndarray]:
    s = {k: np.zeros((N, 3)) for k in ("up_b", "lin_vel_w", "ang_vel_w", "lin_vel_b", "ang_vel_b")}
    s["up_b"][:, 2] = 1.0
    s["base_height"] = np.full(N, 0.46)
    for k in ("q", "qd", "tau"):
        s[k] = np.zeros((N, nj))
    s["foot_pos"] = np.zeros((N, 4, 3))
    s["foot_vel"] = np.zeros((N, 4, 3))
    s["foot_contact"] = np.zeros((N, 4), dtype=np.int32)
    return s


# =========================================================================== kernels
def test_kappa_values():
    # κ(0) = 1/(1 + 2 + 1) = 1/4;  κ(1) = 1/(e + 2 + 1/e) = 1/5.0861612696 = 0.19661193324
    assert ref.kappa(np.array([0.0]))[0] == 0.25
    assert ref.kappa(np.array([1.0]))[0] == pytest.approx(0.19661193324148185, rel=1e-15)
    # the definition itself where it cannot overflow, symmetric, and the σ(x)(1 − σ(x)) form where
    # 1 − σ does not cancel
    x = np.linspace(-30, 30, 601)
    np.testing.assert_allclose(ref.kappa(x), 1.0 / (np.exp(x) + 2.0 + np.exp(-x)), rtol=1e-14)
    xs = np.linspace(-3, 3, 61)
    sig = 1.0 / (1.0 + np.exp(-xs))
    np.testing.assert_allclose(ref.kappa(xs), sig * (1 - sig), rtol=1e-13)
    np.testing.assert_array_equal(ref.kappa(x), ref.kappa(-x))
    # no overflow for huge arguments (the naive 1/(e^x + 2 + e^-x) overflows e^800)
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        big = ref.kappa(np.array([800.0, -800.0, 1e300]))
    assert np.all(big == 0.0)


def test_K_kernels_at_zero():
    # K_angular(0) = −κ(0) = −1/4;  K_linear(0) = −κ(0) − κ(0) = −1/2
    assert ref.K_angular(np.array([0.0]))[0] == -0.25
    assert ref.K_linear(np.array([0.0]))[0] == -0.5
    # K_angular(0.1) = −κ(1);  K_linear(0.1) = −κ(0.1) − κ(1)
    assert ref.K_angular(np.array([0.1]))[0] == pytest.approx(-0.19661193324148185, rel=1e-14)
    assert ref.K_linear(np.array([0.1]), (1.0, 10.0))[0] == pytest.approx(
        -1 / (math.exp(0.1) + 2 + math.exp(-0.1)) - 0.19661193324148185, rel=1e-14
    )


# =========================================================================== command and gait selection
def test_bands_and_codes(multi):
    # bands trot (0.1, 0.5], pace (0.5, 1.0], bound (1.0, 1.5]; the lowest band also holds 0.1
    v = np.array([0.1, 0.3, 0.5, 0.5000001, 1.0, 1.2, 1.5])
    np.testing.assert_array_equal(ref.band_index(v, multi), [0, 0, 0, 1, 1, 2, 2])
    assert multi.gait_names == ["trot", "pace", "bound"]
    np.testing.assert_array_equal(ref.gait_code(v, multi), [0, 0, 0, 1, 1, 2, 2])
    np.testing.assert_array_equal(
        ref.target_phase(v[[1, 3, 5]], multi), [[PI, 0, 0, PI], [PI, 0, PI, 0], [PI, PI, 0, 0]]
    )
    np.testing.assert_array_equal(ref.one_hot(np.array([2, 0]), 3), [[0, 0, 1], [1, 0, 0]])


def test_reset_and_schedules(trot):
    n, B, psi, d, code = ref.reset_cpg(np.array([0.3, 1.4]), trot)
    # B = 2π / 0.5 = 4π, ψ = 0, d = trot's C*
    np.testing.assert_array_equal(n, [0, 0])
    np.testing.assert_allclose(B, 4 * PI)
    np.testing.assert_array_equal(psi, 0.0)
    np.testing.assert_array_equal(d, [[PI, 0, 0, PI]] * 2)
    np.testing.assert_array_equal(code, [0, 0])
    # cpg_decimation = 0.05/0.01 = 5, resample_steps = 2/0.01 = 200
    steps = np.array([0, 1, 5, 200, 400, 401])
    np.testing.assert_array_equal(ref.high_level_due(steps, trot), [1, 0, 1, 1, 1, 0])
    np.testing.assert_array_equal(ref.resample_due(steps, trot), [1, 0, 0, 1, 1, 0])


# =========================================================================== CPG at t = 0
def test_trot_at_t0(trot):
    # n = 0, ψ = 0, d = [π, 0, 0, π] → θ = [π, 0, 0, π]
    _, B, psi, d, _ = ref.reset_cpg(np.array([0.3]), trot)
    theta = ref.leg_phase_angle(B, psi, d, np.array([0]), trot.timing.control_dt)
    np.testing.assert_array_equal(theta, [[PI, 0, 0, PI]])
    # sin θ = 0 for all legs; cos θ = [−1, 1, 1, −1] → FR, RL swing (0), FL, RR stance (1)
    np.testing.assert_allclose(ref.cpg_signal(theta), 0.0, atol=1e-15)
    np.testing.assert_array_equal(ref.stance_mask(theta), [[0, 1, 1, 0]])
    # φ = frac(θ/2π) = [0.5, 0, 0, 0.5]
    np.testing.assert_array_equal(ref.cpg_phase_obs(theta), [[0.5, 0, 0, 0.5]])
    # thighs: 0.5 + 0.6·A·0 = 0.5; calves −1 + 0.6·a: a = (1, 0.5, −0.5, 0, 1) → [−0.7, −1.3, −1, −0.4]
    tgt = ref.joint_targets(np.array([[1.0, 0.5, -0.5, 0.0, 1.0]]), theta, trot)
    np.testing.assert_allclose(tgt, [[0.5, -0.7, 0.5, -1.3, 0.5, -1.0, 0.5, -0.4]], atol=1e-15)
    # n = 25 (t = 0.25 s = half a period, B·t = π): θ = [2π, π, π, 2π], G flips: [1, 0, 0, 1]
    theta = ref.leg_phase_angle(B, psi, d, np.array([25]), trot.timing.control_dt)
    np.testing.assert_allclose(theta, [[2 * PI, PI, PI, 2 * PI]], rtol=1e-15)
    np.testing.assert_array_equal(ref.stance_mask(theta), [[1, 0, 0, 1]])


def test_phase_obs_range():
    theta = np.array([[-1e-17, -PI, 7 * PI, 2 * PI]])
    phi = ref.cpg_phase_obs(theta)
    assert np.all((phi >= 0) & (phi < 1))
    # frac(−π/2π) = frac(−0.5) = 0.5;  frac(3.5) = 0.5;  frac(1) = 0
    np.testing.assert_allclose(phi[0, 1:], [0.5, 0.5, 0.0], atol=1e-15)


# =========================================================================== joints
def test_amplitude_and_targets(trot):
    # θ = π/2 for all legs → sin θ = 1, so thigh = 0.5 + 0.6·A
    theta = np.full((3, 4), PI / 2)
    act = np.zeros((3, 5))
    act[:, 0] = [-1.0, 0.0, 2.0]
    for kind, A in (
        ("relu", [0.0, 0.0, 2.0]),
        ("abs", [1.0, 0.0, 2.0]),
        ("softplus", [math.log(1 + math.exp(-1)), math.log(2), math.log(1 + math.exp(2))]),
    ):
        spec = trot.model_copy(update={"cpg": trot.cpg.model_copy(update={"amplitude": kind})})
        tgt = ref.joint_targets(act, theta, spec)
        np.testing.assert_allclose(tgt[:, 0::2], np.repeat(0.5 + 0.6 * np.array(A)[:, None], 4, 1), rtol=1e-15)
        np.testing.assert_allclose(tgt[:, 1::2], -1.0)
    # softplus is stable at ±1000: A(1000) = 1000, A(−1000) = 0
    np.testing.assert_allclose(ref.amplitude(np.array([1000.0, -1000.0]), "softplus"), [1000.0, 0.0])


def test_targets_12dof_and_end_to_end():
    spec12 = load("trot", robot={"dof": 12})
    theta = np.array([[PI / 2, -PI / 2, 0.0, PI / 2]])  # sin = [1, −1, 0, 1]
    a = np.array([[0.5, 0.1, 0.2, 0.3, 0.4, -1.0, 0.0, 1.0, 0.5]])
    # leg i: hip = 0 + 0.6·a_{5+i}, thigh = 0.5 + 0.6·0.5·sin θ_i, calf = −1 + 0.6·a_{1+i}
    expect = [
        -0.6,
        0.8,
        -0.94,
        0.0,
        0.2,
        -0.88,
        0.6,
        0.5,
        -0.82,
        0.3,
        0.8,
        -0.76,
    ]
    np.testing.assert_allclose(ref.joint_targets(a, theta, spec12), [expect], atol=1e-15)
    assert ref.action_dim(spec12) == 9
    base = load("baseline")
    a = np.arange(8.0)[None] / 10
    # target_j = q0_j + 0.6·a_j, q0 = [0.5, −1] per leg
    np.testing.assert_allclose(ref.joint_targets(a, None, base), [[0.5, -1.0] * 4 + 0.6 * a[0]], atol=1e-15)


def test_pd_torque():
    # τ = clip(40·(target − q) − 1·q̇, ±τmax), τmax = [55, 55] per leg (thigh, calf)
    trot = load("trot", robot={"kp": 40.0, "kd": 1.0})
    target = np.array([[1.0, 0.0, 5.0, -5.0, 0, 0, 0, 0]])
    q = np.zeros((1, 8))
    qd = np.array([[2.0, -3.0, 0, 0, 0, 0, 0, 0]])
    np.testing.assert_allclose(ref.pd_torque(target, q, qd, trot), [[38.0, 3.0, 55.0, -55.0, 0, 0, 0, 0]])
    spec12 = load("trot", robot={"dof": 12})
    tau = ref.pd_torque(np.full((1, 12), 10.0), np.zeros((1, 12)), np.zeros((1, 12)), spec12)
    np.testing.assert_allclose(tau, [[20.0, 55.0, 55.0] * 4])  # hip limit 20


# =========================================================================== synchronizer
def test_synchronizer_period_change_continuous(trot):
    # t = 0.3 s (n = 30), period 0.5 → 0.25: B_old = 4π, B_new = 8π,
    # ψ_new = 0 + (4π − 8π)·0.3 = −1.2π ≡ 0.8π (wrapped).
    n = np.array([30])
    B, psi = np.array([4 * PI]), np.array([0.0])
    d = np.array([[PI, 0.0, 0.0, PI]])
    B_new, psi_new = ref.synchronize(B, psi, np.array([0.25]), n, trot)
    np.testing.assert_allclose(B_new, 8 * PI)
    np.testing.assert_allclose(psi_new, 0.8 * PI, rtol=1e-14)
    dt = trot.timing.control_dt
    before = ref.cpg_signal(ref.leg_phase_angle(B, psi, d, n, dt))
    after = ref.cpg_signal(ref.leg_phase_angle(B_new, psi_new, d, n, dt))
    # sin(4π·0.3 + 0) = sin(1.2π) = −0.5877852523 for FL; sin(1.2π + π) = +0.5877852523 for FR
    np.testing.assert_allclose(
        before, [[0.587785252292473, -0.587785252292473, -0.587785252292473, 0.587785252292473]], rtol=1e-12
    )
    np.testing.assert_allclose(after, before, atol=1e-12)
    # one step later the new frequency shows: FL θ = 8π·0.31 + 0.8π = 3.28π ≡ 1.28π, sin = −0.7705132428
    nxt = ref.cpg_signal(ref.leg_phase_angle(B_new, psi_new, d, n + 1, dt))
    assert nxt[0, 1] == pytest.approx(-0.7705132427757894, rel=1e-11)
    # unwrapped variant gives −1.2π
    _, raw = ref.synchronize(B, psi, np.array([0.25]), n, trot, wrap=False)
    np.testing.assert_allclose(raw, -1.2 * PI, rtol=1e-14)


def test_synchronizer_clips_period():
    # the paper's range: raw 0.05 → 0.1 (B = 20π); raw 3 → 1.0 (B = 2π); at n = 0 ψ is unchanged
    pace = load("pace", cpg={"period": [0.1, 1.0]})
    B_new, psi_new = ref.synchronize(
        np.full(2, 4 * PI), np.array([1.0, 2.0]), np.array([0.05, 3.0]), np.zeros(2, int), pace
    )
    np.testing.assert_allclose(B_new, [20 * PI, 2 * PI])
    np.testing.assert_allclose(psi_new, [1.0, 2.0])


def test_synchronizer_random_changes_continuous(trot):
    rng = np.random.default_rng(0)
    N, dt = 256, trot.timing.control_dt
    B = np.full(N, 4 * PI)
    psi, d = np.zeros(N), np.tile([PI, 0, 0, PI], (N, 1))
    for n in range(0, 400, 5):
        nn = np.full(N, n)
        before = ref.cpg_signal(ref.leg_phase_angle(B, psi, d, nn, dt))
        B, psi = ref.synchronize(B, psi, rng.uniform(0.0, 1.2, N), nn, trot)
        after = ref.cpg_signal(ref.leg_phase_angle(B, psi, d, nn, dt))
        np.testing.assert_allclose(after, before, atol=1e-10)
    assert np.all((psi >= 0) & (psi < 2 * PI))


# =========================================================================== transitions
def test_jump_reproduces_paper(multi):
    # d = trot's C*, ψ = 0.7; v moves to 0.7 (pace), 1.2 (bound), 0.3 (stays trot)
    v = np.array([0.7, 1.2, 0.3])
    d = np.tile([PI, 0.0, 0.0, PI], (3, 1))
    code_old = np.zeros(3, dtype=int)
    d_new, code_new = ref.transition(d, code_old, v, multi)
    np.testing.assert_array_equal(code_new, [1, 2, 0])
    np.testing.assert_array_equal(d_new, [[PI, 0, PI, 0], [PI, PI, 0, 0], [PI, 0, 0, PI]])
    # the paper's C += C*_new − C*_old, C = ψ + d: trot→pace adds [0, 0, π, −π]
    psi = 0.7
    C_paper, code_p = ref.transition_jump_paper(psi + d, code_old, v, multi)
    np.testing.assert_array_equal(code_p, code_new)
    np.testing.assert_allclose(C_paper, psi + d_new, rtol=1e-15)
    np.testing.assert_allclose(C_paper[0] - (psi + d[0]), [0, 0, PI, -PI], atol=1e-15)


def test_smooth_transition_bounded_and_reaches(smooth):
    # r = π / 0.5 s = 2π rad/s, r·Δt = 0.02π = 0.0628 rad per step; trot → pace changes RR by +π
    # and RL by −π (wrap(−π) = +π, so RL goes π → 2π ≡ 0): reached after π / 0.02π = 50 steps.
    step = PI / smooth.transition.duration * smooth.timing.control_dt
    assert step == pytest.approx(0.02 * PI)
    d = np.array([[PI, 0.0, 0.0, PI]])
    code = np.array([0])
    v = np.array([0.7])
    target = np.array([[PI, 0.0, PI, 0.0]])
    for i in range(60):
        d_new, code = ref.transition(d, code, v, smooth)
        assert np.all(np.abs(d_new - d) <= step * (1 + 1e-12))
        d = d_new
        if i == 48:  # 49 steps: still 0.02π short on RR and RL
            np.testing.assert_allclose(ref.angle_error(d, target)[0, 2:], 0.02 * PI, rtol=1e-9)
    np.testing.assert_array_equal(code, [1])
    np.testing.assert_allclose(ref.angle_error(d, target), 0.0, atol=1e-12)
    # and then it stays: further steps move nothing
    d2, _ = ref.transition(d, code, v, smooth)
    np.testing.assert_allclose(d2, d, atol=1e-15)


def test_smooth_keeps_cpg_continuous(smooth):
    # trot → pace → bound sweep at B = 4π: per-step change of sin θ bounded by (B + r)·Δt
    dt = smooth.timing.control_dt
    r = PI / smooth.transition.duration
    B, psi = np.array([4 * PI]), np.array([0.0])
    _, _, _, d, code = ref.reset_cpg(np.array([0.3]), smooth)
    prev = ref.cpg_signal(ref.leg_phase_angle(B, psi, d, np.array([0]), dt))
    for n in range(1, 300):
        v = np.array([0.3 if n < 100 else 0.7 if n < 200 else 1.2])
        d, code = ref.transition(d, code, v, smooth)
        cur = ref.cpg_signal(ref.leg_phase_angle(B, psi, d, np.array([n]), dt))
        assert np.max(np.abs(cur - prev)) <= (B[0] + r) * dt + 1e-12
        prev = cur
    np.testing.assert_allclose(ref.angle_error(d, [[PI, PI, 0, 0]]), 0.0, atol=1e-12)


# =========================================================================== contact and costs
def test_contact_measured(trot):
    # g = touching AND z < 0.03
    contact = np.array([[1, 1, 0, 0]])
    z = np.array([[0.01, 0.05, 0.01, 0.05]])
    np.testing.assert_array_equal(ref.contact_measured(contact, z, trot), [[1, 0, 0, 0]])


def test_c10_hand_made(trot):
    # g = [1, 0, 1, 0], G = [1, 1, 0, 0]: matches FR (1·1) and RL ((1−0)(1−0)) → 2 → c10 = −¼·2 = −0.5
    # all four match → −1; none → 0
    N = 3
    s = zero_state(N)
    g = np.array([[1, 0, 1, 0], [1, 0, 1, 0], [1, 0, 1, 0]])
    G = np.array([[1, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1]])
    a = np.zeros((N, 5))
    c = ref.cost_terms(s, a, a, G, g, np.zeros(N), 1.0, trot)
    np.testing.assert_array_equal(c[:, 9], [-0.5, -1.0, 0.0])
    # end-to-end: c10 = 0 whatever G
    base = load("baseline")
    c = ref.cost_terms(s, np.zeros((N, 8)), np.zeros((N, 8)), G, g, np.zeros(N), 1.0, base)
    np.testing.assert_array_equal(c[:, 9], 0.0)


def test_c6_swing_only_c7_stance_only(trot):
    # every foot at z = 0.02 with v_xy = (3, 4) (‖·‖ = 5), v_z = 0; g = [1, 0, 0, 1], k_c = 0.5
    # c6 = 0.5·Σ_{g=0} (0.07 − 0.02)²·5 = 0.5·2·0.0025·5 = 0.0125
    # c7 = 0.5·Σ_{g=1} 5 = 0.5·10 = 5
    s = zero_state(1)
    s["foot_pos"][:, :, 2] = 0.02
    s["foot_vel"][:, :, 0], s["foot_vel"][:, :, 1] = 3.0, 4.0
    g = np.array([[1, 0, 0, 1]])
    a = np.zeros((1, 5))
    c = ref.cost_terms(s, a, a, g, g, np.zeros(1), 0.5, trot)
    assert c[0, 5] == pytest.approx(0.0125, rel=1e-14)
    assert c[0, 6] == pytest.approx(5.0, rel=1e-14)
    # raising the swing feet above ĥ = 0.07 zeroes c6; raising the stance feet changes neither
    s["foot_pos"][0, [1, 2], 2] = 0.1
    c = ref.cost_terms(s, a, a, g, g, np.zeros(1), 0.5, trot)
    assert c[0, 5] == 0.0 and c[0, 6] == pytest.approx(5.0)
    s["foot_pos"][0, [1, 2], 2] = 0.02
    s["foot_pos"][0, [0, 3], 2] = 0.0
    c = ref.cost_terms(s, a, a, g, g, np.zeros(1), 0.5, trot)
    assert c[0, 5] == pytest.approx(0.0125) and c[0, 6] == pytest.approx(5.0)


def test_cost_terms_hand_made(trot):
    # k_c = 0.5, v = 1
    # ω_w = (0, 0, 0.2): c1 = −κ(10·0.5·0.04) = −κ(0.2)
    # v_w = (0.8, 0.1, −0.1): |v_w − (1,0,0)|₁ = 0.4, c2 = −κ(0.4) − κ(4)
    # τ = (3, 4, 0…): c3 = 0.5·5 = 2.5;  q̇ = (1, 2, 0…): c4 = 0.5·5 = 2.5
    # foot v_z = (1, 0, 0, 2): c5 = 0.5·5 = 2.5 (feet at z = 0.2, no xy velocity: c6 = c7 = 0)
    # up_b = (0.6, 0, 0.8): ‖(0,0,1) − up_b‖ = √(0.36 + 0.04) = √0.4, c8 = 0.5·√0.4
    # a − a_prev = (0, 0.3, 0.4, 0, 0): c9 = 0.5·0.5 = 0.25
    s = zero_state(1)
    s["ang_vel_w"][0] = [0, 0, 0.2]
    s["lin_vel_w"][0] = [0.8, 0.1, -0.1]
    s["tau"][0, :2] = [3, 4]
    s["qd"][0, :2] = [1, 2]
    s["foot_vel"][0, :, 2] = [1, 0, 0, 2]
    s["foot_pos"][0, :, 2] = 0.2
    s["up_b"][0] = [0.6, 0, 0.8]
    a, a_prev = np.array([[0, 0.3, 0.4, 0, 0]]), np.zeros((1, 5))
    g = np.zeros((1, 4), int)
    G = np.array([[1, 1, 1, 1]])

    def with_c2(form):  # the paper's costs, c2 as its Eq. 13 (full) or as its code (forward)
        return trot.model_copy(update={"costs": Costs(linear_velocity_error=form)})

    c = ref.cost_terms(s, a, a_prev, G, g, np.array([1.0]), 0.5, with_c2("full"))[0]
    k = lambda x: 1 / (math.exp(x) + 2 + math.exp(-x))  # noqa: E731
    expect = [-k(0.2), -k(0.4) - k(4.0), 2.5, 2.5, 2.5, 0, 0, 0.5 * math.sqrt(0.4), 0.25, 0.0]
    np.testing.assert_allclose(c, expect, rtol=1e-13, atol=1e-15)
    # forward: |0.8 − 1| = 0.2, c2 = −κ(0.2) − κ(2); the other terms as above
    c = ref.cost_terms(s, a, a_prev, G, g, np.array([1.0]), 0.5, with_c2("forward"))[0]
    np.testing.assert_allclose(c, [expect[0], -k(0.2) - k(2.0), *expect[2:]], rtol=1e-13, atol=1e-15)


def test_reward_sign_rule(trot):
    # r = −0.0025·Σ w·c − 10·fell, with the paper's weights (specs/trot.yaml prices power at 0.3)
    trot = trot.model_copy(update={"costs": Costs()})
    t = np.zeros((4, 10))
    t[0, 2] = 1.0  # c3 = 1 → −0.0025·0.5 = −0.00125
    t[1, 9] = -1.0  # c10 = −1 (all legs match) → +0.0025·300 = +0.75
    t[2, 1] = -0.5  # c2 = K_linear(0) → +0.0025·500·0.5 = +0.625
    fell = np.array([0, 0, 0, 1])  # → −10
    np.testing.assert_allclose(ref.reward_low(t, fell, trot), [-0.00125, 0.75, 0.625, -10.0], rtol=1e-14)
    # on random states: c1, c2, c10 ≤ 0, the rest ≥ 0
    rng = np.random.default_rng(1)
    s = ref.random_state(rng, 512, 8)
    g = ref.contact_measured(s["foot_contact"], s["foot_pos"][:, :, 2], trot)
    G = rng.integers(0, 2, (512, 4))
    a, ap = rng.normal(size=(512, 5)), rng.normal(size=(512, 5))
    c = ref.cost_terms(s, a, ap, G, g, rng.uniform(0.1, 1.5, 512), 0.3, trot)
    assert np.all(c[:, [0, 1, 9]] <= 0) and np.all(c[:, 2:9] >= 0)
    # each cost ≥ 0 lowers the reward, each ≤ 0 term raises it
    np.testing.assert_array_less(-1e-18, ref.weighted_terms(c, trot)[:, [0, 1, 9]] + 1e-18)


def test_reward_high_stops_at_first_done():
    # S = 5 sub-steps, 3 envs
    r = np.array([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [4.0, 4.0, 4.0], [8.0, 8.0, 8.0], [16.0, 16.0, 16.0]])
    dones = np.array([[0, 0, 1], [0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 0]])
    # env 0: first done at sub-step 2 → 1 + 2 + 4 = 7; env 1: never → 31; env 2: at 0 → 1
    np.testing.assert_array_equal(ref.reward_high(r, dones), [7.0, 31.0, 1.0])


# =========================================================================== curriculum, energy
def test_curriculum():
    # k_c after 3 iterations = 0.3^(0.999³) = 0.3^0.997002999 = 0.3010844476
    assert ref.curriculum(0.3, 0.999, 3) == pytest.approx(0.3 ** (0.999**3), rel=1e-14)
    assert ref.curriculum(0.3, 0.999, 3) == pytest.approx(0.30108444764333636, rel=1e-14)
    assert ref.curriculum(0.3, 0.999, 0) == 0.3


def test_energy():
    # 2 physics steps, 1 env, 2 joints: |2·3| + |−1·4| = 10, then |1·1| + |0| = 1 → 11·0.0025 = 0.0275
    tau = np.array([[[2.0, -1.0]], [[1.0, 5.0]]])
    qd = np.array([[[3.0, 4.0]], [[1.0, 0.0]]])
    np.testing.assert_allclose(ref.energy(tau, qd, 0.0025), [0.0275], rtol=1e-14)


# =========================================================================== observations
def test_observations(trot, multi):
    rng = np.random.default_rng(2)
    s = ref.random_state(rng, 3, 8)
    T, phi = np.array([0.5, 0.3, 0.2]), rng.uniform(0, 1, (3, 4))
    v = np.array([0.1, 0.2, 0.3])
    paper_trot = load("trot", policy={"low_observes_command": False})  # the paper's: no command
    o = ref.observation_low(s, T, phi, np.array([0, 0, 0]), paper_trot)
    assert o.shape == (3, 31) == (3, ref.observation_dim(paper_trot))
    # the shipped trot's low level also observes the command, last
    o_cmd = ref.observation_low(s, T, phi, np.array([0, 0, 0]), trot, v)
    assert o_cmd.shape == (3, 32) == (3, ref.observation_dim(trot))
    np.testing.assert_array_equal(o_cmd[:, :31], o)
    np.testing.assert_array_equal(o_cmd[:, 31], v)
    np.testing.assert_array_equal(o[:, 0], s["base_height"])
    np.testing.assert_array_equal(o[:, 1:4], s["up_b"])
    np.testing.assert_array_equal(o[:, 4:12], s["q"])
    np.testing.assert_array_equal(o[:, 12:15], s["lin_vel_b"])
    np.testing.assert_array_equal(o[:, 15:18], s["ang_vel_b"])
    np.testing.assert_array_equal(o[:, 18:26], s["qd"])
    np.testing.assert_array_equal(o[:, 26], T)
    np.testing.assert_array_equal(o[:, 27:31], phi)
    o = ref.observation_low(s, T, phi, np.array([2, 0, 1]), multi, v)  # the gait code, then the command
    assert o.shape == (3, 35) == (3, ref.observation_dim(multi))
    np.testing.assert_array_equal(o[:, 31:34], [[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(o[:, 34], v)
    base = load("baseline")
    o = ref.observation_end_to_end(s, v)
    assert o.shape == (3, 27) == (3, ref.observation_dim(base))
    np.testing.assert_array_equal(o[:, 26], v)
    np.testing.assert_array_equal(ref.observation_high(v), v[:, None])
    s12 = ref.random_state(rng, 3, 12)
    spec12 = load("multigait", robot={"dof": 12})
    assert ref.observation_low(s12, T, phi, np.zeros(3, int), spec12, v).shape == (3, 35 + 1 + 4 + 3)


def test_random_state_branches(trot):
    rng = np.random.default_rng(3)
    s = ref.random_state(rng, 4096, 8)
    assert set(s) == set(ref.STATE_KEYS)
    np.testing.assert_allclose(np.linalg.norm(s["up_b"], axis=1), 1.0, rtol=1e-12)
    assert np.all(s["up_b"][:, 2] > 0.5)
    # body-frame speeds are rotations of the world-frame ones
    np.testing.assert_allclose(np.linalg.norm(s["lin_vel_b"], axis=1), np.linalg.norm(s["lin_vel_w"], axis=1))
    z = s["foot_pos"][:, :, 2]
    g = ref.contact_measured(s["foot_contact"], z, trot)
    touching = s["foot_contact"] != 0
    assert np.any(g == 1) and np.any((g == 0) & touching) and np.any(~touching)  # both contact branches
    assert np.any((g == 0) & (z < 0.07)) and np.any((g == 0) & (z > 0.07))  # both clearance branches
    assert np.all((s["base_height"] >= 0.2) & (s["base_height"] <= 0.6))


def test_wrap_pi():
    # wrap into (−π, π]: −π → π, π → π, 3π → π, π + 0.1 → −π + 0.1
    np.testing.assert_allclose(
        ref.wrap_pi(np.array([-PI, PI, 3 * PI, PI + 0.1, 0.0])), [PI, PI, PI, -PI + 0.1, 0.0], atol=1e-15
    )
