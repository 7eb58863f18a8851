"""The compiled gait kernels agree with the independent float64 NumPy reference (tests/reference_gait.py)
on random batched states, for every shipped spec and for random valid specs; the synchronizer and the
smooth transition keep the CPG signal continuous; compilation is cached per distinct spec."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
import warp as wp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gaitspec import GaitSpec
from gaitspec.io import load_spec
from gaitspec.overrides import apply_overrides
from hgait_warp.gait import compiler
from hgait_warp.gait.episode import begin_cpg_window

try:
    from tests import reference_gait as ref
except ImportError:  # pytest run from inside tests/
    import reference_gait as ref

SPECS = sorted(Path(__file__).resolve().parents[1].joinpath("specs").glob("*.yaml"))
DEVICE = "cpu"
N = 64
RTOL, ATOL = 1e-5, 1e-5  # atol: float32 state fed to both sides; values near 0 have no relative scale


def arr(x, dtype=wp.float32):
    return wp.array(np.ascontiguousarray(x), dtype=dtype, device=DEVICE)


def launch(kernel, inputs=(), outputs=()):
    wp.launch(kernel, dim=N, inputs=list(inputs), outputs=list(outputs), device=DEVICE)


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def random_cpg(rng, spec: GaitSpec):
    lo, hi = spec.cpg.period
    B = f32(2 * math.pi / rng.uniform(lo, hi, N))
    psi = f32(rng.uniform(0, 2 * math.pi, N))
    d = f32(rng.uniform(-math.pi, 3 * math.pi, (N, 4)))
    n = rng.integers(0, spec.timing.episode_steps, N)
    return B, psi, d, n


def check_costs(spec: GaitSpec, rng) -> None:
    kn = compiler.compile_gait(spec)
    nj, na = spec.robot.dof, kn.constants.num_actions
    state = {k: f32(v) for k, v in ref.random_state(rng, N, nj).items()}
    state["foot_contact"] = state["foot_contact"].astype(np.int32)
    action, prev = f32(rng.normal(0, 1, (N, na))), f32(rng.normal(0, 1, (N, na)))
    stance = rng.integers(0, 2, (N, 4))
    fell = rng.integers(0, 2, N)
    v = f32(rng.uniform(*spec.command.velocity, N))
    k_c = float(np.float32(rng.uniform(0.3, 1.0)))
    terms, reward = wp.zeros((N, 10), dtype=wp.float32, device=DEVICE), wp.zeros(N, dtype=wp.float32, device=DEVICE)
    launch(
        kn.costs,
        inputs=[
            arr([k_c]),
            arr(v),
            arr(state["lin_vel_w"]),
            arr(state["ang_vel_w"]),
            arr(state["up_b"]),
            arr(state["qd"]),
            arr(state["tau"]),
            arr(state["foot_pos"]),
            arr(state["foot_vel"]),
            arr(state["foot_contact"], wp.int32),
            arr(stance, wp.int32),
            arr(action),
            arr(prev),
            arr(fell, wp.int32),
        ],
        outputs=[terms, reward],
    )
    g = ref.contact_measured(state["foot_contact"], state["foot_pos"][..., 2], spec)
    G = stance if spec.controller == "hierarchical" else None
    expected = ref.cost_terms(state, action, prev, G, g, v, k_c, spec)
    np.testing.assert_allclose(terms.numpy(), expected, rtol=RTOL, atol=ATOL)
    scale = np.abs(ref.weighted_terms(expected, spec, k_c)).sum(1) + spec.costs.termination_penalty
    # relative to the sum of the magnitudes it adds up (the float32 sum cancels terms of both signs)
    error = np.abs(reward.numpy() - ref.reward_low(expected, fell, spec, k_c)) / scale
    assert error.max() < RTOL, f"reward relative error {error.max():.2e}"


def check_cpg(spec: GaitSpec, rng) -> None:
    kn = compiler.compile_gait(spec)
    k = kn.constants
    B, psi, d, n = random_cpg(rng, spec)
    # synchronizer
    lo, hi = spec.cpg.period
    raw = f32(rng.uniform(lo - 0.2, hi + 0.2, (N, 1)))
    freq_w, psi_w = arr(B), arr(psi)
    launch(kn.synchronize, inputs=[arr(raw), arr(n, wp.int32)], outputs=[freq_w, psi_w])
    B_ref, _ = ref.synchronize(B, psi, raw[:, 0], n, spec)
    np.testing.assert_allclose(freq_w.numpy(), B_ref, rtol=1e-6)
    # ψ with the float32 B_new the env stores (checked just above): (B − B_new)·t would amplify
    # a one-ulp difference of B_new by t otherwise
    t = n * spec.timing.control_dt
    psi_ref = ref.wrap_2pi(psi + (B - freq_w.numpy().astype(np.float64)) * t)
    assert ref.angle_error(psi_w.numpy(), psi_ref).max() < 1e-5
    # CPG signal, leg phase, stance mask and joint targets
    action = f32(rng.normal(0, 1, (N, k.num_actions)))
    theta_w = wp.zeros((N, 4), dtype=wp.float32, device=DEVICE)
    stance_w = wp.zeros((N, 4), dtype=wp.int32, device=DEVICE)
    targets_w = wp.zeros((N, k.nj), dtype=wp.float32, device=DEVICE)
    launch(
        kn.joint_targets,
        inputs=[arr(action), arr(n, wp.int32), arr(B), arr(psi), arr(d)],
        outputs=[theta_w, stance_w, targets_w],
    )
    theta_ref = ref.leg_phase_angle(B, psi, d, n, spec.timing.control_dt)
    np.testing.assert_allclose(targets_w.numpy(), ref.joint_targets(action, theta_ref, spec), rtol=RTOL, atol=ATOL)
    if k.hierarchical:
        assert ref.angle_error(theta_w.numpy(), theta_ref).max() < 1e-5
        away = np.abs(np.cos(theta_ref)) > 1e-4  # the mask flips at cos θ = 0
        assert np.array_equal(stance_w.numpy()[away], ref.stance_mask(theta_ref)[away])


def check_selection_and_observation(spec: GaitSpec, rng) -> None:
    kn = compiler.compile_gait(spec)
    k = kn.constants
    B, psi, d, n = random_cpg(rng, spec)
    n = n - n % spec.timing.resample_steps + 1  # not a resampling step: the command stays as given
    v = f32(rng.uniform(*spec.command.velocity, N))
    code_old = rng.integers(0, k.num_gaits, N)
    offset_w, code_w, v_w = arr(d), arr(code_old, wp.int32), arr(v)
    obs_high = wp.zeros((N, 1), dtype=wp.float32, device=DEVICE)
    launch(
        kn.select_gait,
        inputs=[0, arr(np.zeros(N), wp.int32), arr(np.full(N, -1.0))],
        outputs=[
            arr(n, wp.int32),
            arr(np.zeros(N), wp.int32),
            v_w,
            arr(B),
            arr(psi),
            offset_w,
            code_w,
            wp.zeros((N, k.num_actions), dtype=wp.float32, device=DEVICE),
            obs_high,
        ],
    )
    if k.hierarchical:
        d_ref, code_ref = ref.transition(d, code_old, v, spec)
        assert np.array_equal(code_w.numpy(), code_ref)
        assert ref.angle_error(offset_w.numpy(), d_ref).max() < 1e-5
    np.testing.assert_array_equal(obs_high.numpy()[:, 0], v_w.numpy())
    # observations from qpos / qvel
    quat = rng.normal(0, 1, (N, 4)) * [1, 0.2, 0.2, 0.5] + [3, 0, 0, 0]
    quat = f32(quat / np.linalg.norm(quat, axis=1, keepdims=True))
    qpos = f32(
        np.concatenate(
            [rng.normal(0, 1, (N, 2)), rng.uniform(0.2, 0.6, (N, 1)), quat, rng.normal(0, 1, (N, k.nj))], axis=1
        )
    )
    qvel = f32(rng.normal(0, 1, (N, 6 + k.nj)))
    obs_w = wp.zeros((N, k.num_obs_low), dtype=wp.float32, device=DEVICE)
    code = rng.integers(0, k.num_gaits, N)
    launch(
        kn.observe_low,
        inputs=[arr(qpos), arr(qvel), arr(v), arr(n, wp.int32), arr(B), arr(psi), arr(d), arr(code, wp.int32)],
        outputs=[obs_w],
    )
    w, x, y, z = quat.T
    rot = np.stack(
        [  # body → world, float64, from the unit quaternion (w, x, y, z)
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )
    state = {
        "base_height": qpos[:, 2],
        "up_b": rot[:, 2, :],
        "q": qpos[:, 7:],
        "lin_vel_b": np.einsum("nji,nj->ni", rot, qvel[:, :3]),
        "ang_vel_b": qvel[:, 3:6],
        "qd": qvel[:, 6:],
    }
    if k.hierarchical:
        theta = ref.leg_phase_angle(B, psi, d, n, spec.timing.control_dt)
        expected = ref.observation_low(state, 2 * math.pi / B, ref.cpg_phase_obs(theta), code, spec, v)
        got = obs_w.numpy().astype(np.float64)
        phase = slice(k.num_obs_robot + 1, k.num_obs_robot + 5)
        circular = np.abs((got[:, phase] - expected[:, phase] + 0.5) % 1.0 - 0.5)
        assert circular.max() < 1e-5
        got[:, phase] = expected[:, phase]
    else:
        expected = ref.observation_end_to_end(state, v)
        got = obs_w.numpy()
    np.testing.assert_allclose(got, expected, rtol=RTOL, atol=1e-5)


def check_episode(spec: GaitSpec, rng) -> None:
    """The high level's reward is the sum of its sub-steps' rewards up to and including the first done."""
    kn = compiler.compile_gait(spec)
    k = kn.constants
    S = k.cpg_decimation
    rewards = f32(rng.normal(0, 1, (S, N)))
    fell = rng.random((S, N)) < 0.1
    z = lambda dtype=wp.float32: wp.zeros(N, dtype=dtype, device=DEVICE)  # noqa: E731
    high_reward, alive, high_done, high_timeout = z(), z(wp.int32), z(wp.int32), z(wp.int32)
    launch(begin_cpg_window, outputs=[high_reward, alive, high_done, high_timeout])
    n = arr(np.zeros(N), wp.int32)
    dones = []
    for s in range(S):
        done, timeout, valid = z(wp.int32), z(wp.int32), z(wp.int32)
        launch(
            kn.advance_episode,
            inputs=[
                wp.zeros((N, k.num_actions), dtype=wp.float32, device=DEVICE),
                arr(fell[s], wp.int32),
                arr(np.zeros(N), wp.int32),
            ],
            outputs=[
                n,
                wp.zeros((N, k.num_actions), dtype=wp.float32, device=DEVICE),
                wp.zeros((N, 10), dtype=wp.float32, device=DEVICE),
                arr(rewards[s]),
                done,
                timeout,
                valid,
                high_reward,
                alive,
                high_done,
                high_timeout,
                wp.zeros(1, dtype=wp.int32, device=DEVICE),
            ],
        )
        dones.append(done.numpy())
    np.testing.assert_allclose(high_reward.numpy(), ref.reward_high(rewards, np.array(dones)), rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(high_done.numpy(), np.array(dones).any(0))


CHECKS = (check_costs, check_cpg, check_selection_and_observation, check_episode)


@pytest.mark.parametrize("path", SPECS, ids=[p.stem for p in SPECS])
@pytest.mark.parametrize("check", CHECKS, ids=[c.__name__ for c in CHECKS])
def test_kernels_match_reference_on_shipped_specs(path, check):
    check(load_spec(path), np.random.default_rng(abs(hash(path.stem)) % 2**32))


def test_the_amplitude_floor_holds_the_thighs_swinging():
    # cpg.amplitude_min 0.3: actions drawn from N(0, 1) put about half the raw amplitudes below the floor
    spec = load_spec(SPECS[0].parent / "multigait.yaml")
    spec = spec.model_copy(update={"cpg": spec.cpg.model_copy(update={"amplitude_min": 0.3})})
    check_cpg(spec, np.random.default_rng(5))


@st.composite
def valid_specs(draw) -> GaitSpec:
    phases = st.floats(-2 * math.pi, 2 * math.pi, allow_nan=False)
    num_gaits = draw(st.integers(1, 4))
    gaits = {f"g{i}": {"phase": draw(st.lists(phases, min_size=4, max_size=4))} for i in range(num_gaits)}
    lo = draw(st.floats(0.05, 0.5))
    hi = lo + draw(st.floats(0.2, 2.0))
    cuts = sorted(draw(st.lists(st.floats(0.05, 0.95), min_size=num_gaits - 1, max_size=num_gaits - 1, unique=True)))
    edges = [lo] + [lo + c * (hi - lo) for c in cuts] + [hi]
    bands = [{"gait": f"g{i}", "velocity": [edges[i], edges[i + 1]]} for i in range(num_gaits)]
    sim_dt = draw(st.sampled_from([0.002, 0.0025, 0.005]))
    control_dt = sim_dt * draw(st.integers(1, 6))
    cpg_dt = control_dt * draw(st.integers(1, 8))
    weights = {
        name: {"weight": draw(st.floats(0, 1000))}
        for name in ("angular_velocity", "linear_velocity", "torque", "joint_speed", "foot_slip", "smoothness")
    }
    t_lo = draw(st.floats(0.1, 0.5))
    return GaitSpec.model_validate(
        {
            "name": "random",
            "controller": draw(st.sampled_from(["hierarchical", "end_to_end"])),
            "robot": {"dof": draw(st.sampled_from([8, 12])), "action_scale": draw(st.floats(0.1, 1.0))},
            "timing": {
                "sim_dt": sim_dt,
                "control_dt": control_dt,
                "cpg_dt": cpg_dt,
                "episode_length": cpg_dt * draw(st.integers(20, 200)),
                "command_resample": cpg_dt * 10,
            },
            "command": {"velocity": [lo, hi]},
            "cpg": {
                "period": [t_lo, t_lo + 0.5],
                "initial_period": t_lo + 0.25,
                "amplitude": draw(st.sampled_from(["relu", "abs", "softplus"])),
                "amplitude_min": draw(st.sampled_from([0.0, 0.05, 0.3])),
            },
            "gaits": gaits,
            "bands": bands,
            "transition": {"mode": draw(st.sampled_from(["jump", "smooth"])), "duration": draw(st.floats(0.05, 2.0))},
            "costs": {
                **weights,
                "foot_clearance": {"weight": draw(st.floats(0, 2e4)), "target_height": draw(st.floats(0.02, 0.15))},
                "contact_height": draw(st.floats(0.02, 0.06)),
            },
            "train": {"rollout_steps": round(cpg_dt / control_dt) * 4},
        }
    )


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(spec=valid_specs(), seed=st.integers(0, 2**16))
def test_kernels_match_reference_on_random_specs(spec, seed):
    rng = np.random.default_rng(seed)
    for check in CHECKS:
        check(spec, rng)


def test_synchronizer_keeps_cpg_continuous_across_random_period_changes():
    spec = load_spec(SPECS[0].parent / "trot.yaml")
    kn = compiler.compile_gait(spec)
    rng = np.random.default_rng(3)
    B, psi, d, _ = random_cpg(rng, spec)
    freq, psi_w, offset = arr(B), arr(psi), arr(d)
    dt = spec.timing.control_dt
    theta_w = wp.zeros((N, 4), dtype=wp.float32, device=DEVICE)
    stance = wp.zeros((N, 4), dtype=wp.int32, device=DEVICE)
    targets = wp.zeros((N, 8), dtype=wp.float32, device=DEVICE)
    action = arr(np.ones((N, 5)))
    for step in range(0, 400, spec.timing.cpg_decimation):
        n = arr(np.full(N, step), wp.int32)
        launch(kn.joint_targets, inputs=[action, n, freq, psi_w, offset], outputs=[theta_w, stance, targets])
        before = np.sin(theta_w.numpy().astype(np.float64))
        launch(kn.synchronize, inputs=[arr(rng.uniform(0.0, 1.2, (N, 1))), n], outputs=[freq, psi_w])
        launch(kn.joint_targets, inputs=[action, n, freq, psi_w, offset], outputs=[theta_w, stance, targets])
        after = np.sin(theta_w.numpy().astype(np.float64))
        assert np.abs(after - before).max() < 1e-4, f"CPG jumps at step {step}"
    del dt


def _sweep_max_target_change(mode: str) -> tuple[float, float]:
    """Max per-step change of a thigh target through a trot → pace → bound command sweep."""
    spec = load_spec(SPECS[0].parent / "multigait.yaml")
    spec = spec.model_copy(update={"transition": spec.transition.model_copy(update={"mode": mode})})
    kn = compiler.compile_gait(spec)
    k = kn.constants
    steps = 300
    v_sweep = np.linspace(0.3, 1.5, steps)  # crosses both band edges
    # ψ = π/2: with the gaits' offsets of 0 or π each leg's CPG signal sits at ±1
    freq, psi = arr(np.full(N, 2 * math.pi / 0.5)), arr(np.full(N, math.pi / 2))
    offset, code = arr(np.tile(k.phase_table[0], (N, 1))), arr(np.zeros(N), wp.int32)
    theta = wp.zeros((N, 4), dtype=wp.float32, device=DEVICE)
    stance = wp.zeros((N, 4), dtype=wp.int32, device=DEVICE)
    targets = wp.zeros((N, 8), dtype=wp.float32, device=DEVICE)
    action = arr(np.tile([1.0, 0, 0, 0, 0], (N, 1)))
    prev, worst, worst_cpg = None, 0.0, 0.0
    prev_cpg = None
    for step in range(steps):
        n = arr(np.full(N, step * 7 + 1), wp.int32)  # never a resampling step
        launch(
            kn.select_gait,
            inputs=[0, arr(np.zeros(N), wp.int32), arr(np.full(N, v_sweep[step]))],
            outputs=[
                n,
                arr(np.zeros(N), wp.int32),
                arr(np.zeros(N)),
                freq,
                psi,
                offset,
                code,
                wp.zeros((N, 5), dtype=wp.float32, device=DEVICE),
                wp.zeros((N, 1), dtype=wp.float32, device=DEVICE),
            ],
        )
        launch(
            kn.joint_targets,
            inputs=[action, arr(np.zeros(N), wp.int32), freq, psi, offset],
            outputs=[theta, stance, targets],
        )
        thighs = targets.numpy()[0, 0::2].astype(np.float64)
        cpg = np.sin(theta.numpy()[0].astype(np.float64))
        if prev is not None:
            worst = max(worst, np.abs(thighs - prev).max())
            worst_cpg = max(worst_cpg, np.abs(cpg - prev_cpg).max())
        prev, prev_cpg = thighs, cpg
    return worst, worst_cpg


def test_transition_modes_on_a_trot_pace_bound_sweep():
    """At fixed time the only change comes from the gait's phase offsets: `jump` steps the CPG signal
    (the paper's weakness), `smooth` bounds each step by the phase rate."""
    jump_target, jump_cpg = _sweep_max_target_change("jump")
    smooth_target, smooth_cpg = _sweep_max_target_change("smooth")
    spec = load_spec(SPECS[0].parent / "multigait.yaml")
    max_phase_step = math.pi / spec.transition.duration * spec.timing.control_dt
    print(f"max per-step thigh-target change: jump {jump_target:.4f} rad, smooth {smooth_target:.4f} rad")
    assert jump_cpg > 1.0  # a phase jump of π flips sin: a step of up to 2
    assert smooth_cpg <= max_phase_step + 1e-5  # |Δ sin| ≤ |Δθ|
    assert smooth_target <= spec.robot.action_scale * max_phase_step + 1e-5
    assert jump_target > 10 * smooth_target


def test_same_spec_compiles_once_and_a_weight_change_compiles_anew():
    spec = load_spec(SPECS[0].parent / "trot.yaml")
    first = compiler.compile_gait(spec)
    count = compiler.compiled_count()
    again = compiler.compile_gait(load_spec(SPECS[0].parent / "trot.yaml"))
    assert again is first and compiler.compiled_count() == count
    heavier = spec.model_copy(deep=True)
    heavier.costs.torque.weight = 0.75
    other = compiler.compile_gait(heavier)
    assert other is not first and compiler.compiled_count() == count + 1
    assert other.costs.module.name != first.costs.module.name
    other.costs.module.load(wp.get_device(DEVICE))
    first.costs.module.load(wp.get_device(DEVICE))
    assert other.costs.module.get_module_hash() != first.costs.module.get_module_hash()


def test_costs_with_the_forward_velocity_error_match_reference():
    # costs.linear_velocity_error = forward: c2 on |v_x - v_cmd| alone, as the paper's public code has it
    spec = load_spec(SPECS[0])
    spec = spec.model_copy(update={"costs": spec.costs.model_copy(update={"linear_velocity_error": "forward"})})
    check_costs(spec, np.random.default_rng(7))


def test_costs_with_the_codes_joint_speed_norm_match_reference():
    # costs.joint_speed_norm = abs: c4 on sum |qd|, as the paper's public code has it
    spec = load_spec(SPECS[0])
    spec = spec.model_copy(update={"costs": spec.costs.model_copy(update={"joint_speed_norm": "abs"})})
    check_costs(spec, np.random.default_rng(11))


def test_costs_with_the_power_torque_norm_match_reference():
    # costs.torque_norm = power: c3 on sum |tau * qd|, the mechanical power the evaluation reports
    spec = load_spec(SPECS[0])
    spec = spec.model_copy(update={"costs": spec.costs.model_copy(update={"torque_norm": "power"})})
    check_costs(spec, np.random.default_rng(13))


def test_costs_with_c3_raised_by_the_curriculum_match_reference():
    # costs.torque.initial_weight below its weight: c3's price rises with k_c (power from 0.3 at k_c0 to 0.9)
    spec = apply_overrides(
        load_spec(SPECS[0].parent / "multigait.yaml"),
        ["costs.torque.initial_weight=0.3", "costs.torque.weight=0.9", "costs.leg_phase.initial_weight=600"],
    )
    assert compiler.compile_gait(spec).constants.weight_ease[2] == pytest.approx(-0.6)
    for seed in (29, 31):
        check_costs(spec, np.random.default_rng(seed))


def test_costs_with_c10_eased_by_the_curriculum_match_reference():
    # costs.leg_phase.initial_weight: w10 from 900 at k_c0 to 300 at k_c = 1, linear in k_c
    spec = load_spec(SPECS[0].parent / "multigait.yaml")
    leg_phase = spec.costs.leg_phase.model_copy(update={"initial_weight": 900.0})
    spec = spec.model_copy(update={"costs": spec.costs.model_copy(update={"leg_phase": leg_phase})})
    for seed in (17, 19):
        check_costs(spec, np.random.default_rng(seed))


@pytest.mark.parametrize("name", ["trot", "multigait"])
def test_low_observation_with_the_command_matches_reference(name):
    # policy.low_observes_command: the command velocity after the CPG part (and the one-hot code)
    spec = apply_overrides(load_spec(SPECS[0].parent / f"{name}.yaml"), ["policy.low_observes_command=true"])
    k = compiler.compile_gait(spec).constants
    assert k.num_obs_low == ref.observation_dim(spec) == {"trot": 32, "multigait": 35}[name]
    check_selection_and_observation(spec, np.random.default_rng(23))


def test_the_eased_c10_weight_by_hand():
    # one world, every foot where the CPG wants it (c10 = -1) and nothing else moving: r = -time_scale * w10 * c10,
    # w10 = 300 + 600 * (1 - k_c) / 0.7; at k_c0 = 0.3 it is 900, at k_c = 0.65 600, at 1 300
    spec = load_spec(SPECS[0].parent / "multigait.yaml")
    assert (spec.costs.leg_phase.weight, spec.curriculum.k_c0) == (300.0, 0.3)
    leg_phase = spec.costs.leg_phase.model_copy(update={"initial_weight": 900.0})
    spec = spec.model_copy(update={"costs": spec.costs.model_copy(update={"leg_phase": leg_phase})})
    w = spec.costs.weights()
    kn = compiler.compile_gait(spec)
    nj, na = spec.robot.dof, kn.constants.num_actions
    for k_c, w10 in ((0.3, 900.0), (0.65, 600.0), (1.0, 300.0)):
        terms, reward = wp.zeros((1, 10), dtype=wp.float32, device=DEVICE), wp.zeros(1, dtype=wp.float32, device=DEVICE)
        foot_pos = np.zeros((1, 4, 3))
        foot_pos[..., 2] = 0.01  # below contact_height: in contact
        up = np.array([[0.0, 0.0, 1.0]])
        zeros = np.zeros
        wp.launch(
            kn.costs,
            dim=1,
            device=DEVICE,
            inputs=[
                arr([k_c]),
                arr([0.0]),
                arr(zeros((1, 3))),
                arr(zeros((1, 3))),
                arr(up),
                arr(zeros((1, nj))),
                arr(zeros((1, nj))),
                arr(foot_pos),
                arr(zeros((1, 4, 3))),
                arr(np.ones((1, 4)), wp.int32),
                arr(np.ones((1, 4)), wp.int32),
                arr(zeros((1, na))),
                arr(zeros((1, na))),
                arr([0], wp.int32),
            ],
            outputs=[terms, reward],
        )
        t = terms.numpy()[0]
        assert t[9] == -1.0 and np.all(t[2:9] == 0.0)
        # c1 and c2 at zero error: -1/4 and -1/4 - 1/4 (the logistic kernel at 0)
        expected = -spec.costs.time_scale * (w[0] * -0.25 + w[1] * -0.5 + w10 * -1.0)
        assert reward.numpy()[0] == pytest.approx(expected, rel=1e-6), k_c


# --------------------------------------------------------------------------- the launch boundary
def _kind(name: str) -> int:
    """0: a model constant (plain name), 1: data the kernel reads (``_in``), 2: data it writes (``_out``)."""
    return 2 if name.endswith("_out") else 1 if name.endswith("_in") else 0


def _buffer_names(*scopes) -> dict[int, set[str]]:
    """id -> the names (leading underscore dropped, with a scope's prefix) under which each Warp array
    of the (prefix, object) scopes is held."""
    names: dict[int, set[str]] = {}
    for prefix, obj in scopes:
        for name, value in vars(obj).items():
            if isinstance(value, wp.array):
                names.setdefault(id(value), set()).add(prefix + name.lstrip("_"))
    return names


@pytest.mark.slow
def test_env_launches_pass_each_buffer_under_its_own_name(monkeypatch):
    """Every launch of our kernels (gait, world and randomisation) in a reset, a high- and a low-level
    step of an env with randomised dynamics, pushes and observation noise: the kernel's parameters
    are grouped model / ``_in`` / ``_out``, the inputs fill exactly the model and ``_in`` ones and the
    outputs the ``_out`` ones, and each ``_in`` / ``_out`` array is the env, world, MuJoCo Warp or
    randomisation buffer whose name is the parameter's stem."""
    from hgait_warp.sim.env import GaitEnv

    seen = {}
    real_launch = wp.launch

    def recording_launch(kernel, *args, inputs=(), outputs=(), **kwargs):
        if kernel.func.__module__.startswith("hgait_warp."):
            seen.setdefault(kernel.func.__name__, []).append(
                ([a.label for a in kernel.adj.args], list(inputs), list(outputs))
            )
        return real_launch(kernel, *args, inputs=inputs, outputs=outputs, **kwargs)

    spec = GaitSpec.model_validate(
        {
            "name": "launch-names",
            "gaits": {"trot": {"phase": ["pi", 0, 0, "pi"]}},
            "randomization": {
                "friction": [0.6, 1.0],
                "trunk_mass_scale": [0.9, 1.1],
                "trunk_com_offset": [[-0.01, 0.01], [-0.01, 0.01], [-0.01, 0.01]],
                "latency": [0, 1],
                "pushes": {"interval": 0.02, "velocity": [0.1, 0.2]},
                "observation_noise": {"joint_vel": 0.5},
            },
        }
    )
    env = GaitEnv(spec, 2)
    monkeypatch.setattr(wp, "launch", recording_launch)
    env.reset()
    env.step_high()
    env.step()
    w = env.world
    names = _buffer_names(("", env.buf), ("", w), ("", w.d), ("contact_", w.d.contact), ("", w.m), ("", w.domain))
    names[id(w.state)] = {"state"}  # the robot state's buffers as one struct
    aliases = {"mask": {"done", "all_envs"}, "reset_mask": {"done", "all_envs"}}  # the worlds to reset
    gait = {"select_gait", "synchronize", "joint_targets", "costs", "advance_episode", "observe_low"}
    world = {"joint_pd_torque", "robot_state", "contact_flags", "record_overflow", "reset_physics_state"}
    assert gait | world | {"observation_noise", "begin_cpg_window", "reset_robot_state"} <= set(seen)
    assert {"sample_domain", "push_trunk"} <= set(seen)
    for key, launches in seen.items():
        for params, inputs, outputs in launches:
            kinds = [_kind(p) for p in params]
            assert kinds == sorted(kinds), f"{key}: parameters not grouped model / _in / _out: {params}"
            assert [_kind(p) for p in params[: len(inputs)]] == [k for k in kinds if k < 2], key
            assert len(inputs) + len(outputs) == len(params), key
            for param, value in zip(params, inputs + outputs):
                if _kind(param) == 0:
                    continue
                stem = param.rsplit("_", 1)[0]
                held = names.get(id(value), set())
                assert held & aliases.get(stem, {stem}), f"{key}.{param} gets {held or type(value).__name__}"


def record_launches(monkeypatch) -> dict:
    """(module, block size) of every Warp kernel launched from now on (``wp.launch``, ``wp.launch_tiled``), each
    mapped to whether the module was already loaded for that block size at its first launch."""
    from warp._src.context import _resolve_launch_block_dim

    launched: dict = {}
    real_launch, real_tiled = wp.launch, wp.launch_tiled

    def note(kernel, dim, block_dim, device):
        if math.prod(dim if isinstance(dim, (tuple, list)) else (dim,)) > 0:  # Warp loads nothing for an empty
            dev = wp.get_device(device)  # launch (MuJoCo Warp's sensors, of which we have none)
            size = _resolve_launch_block_dim(dev, block_dim)
            launched.setdefault((kernel.module, size), (dev.context, size) in kernel.module.execs)

    def launch(kernel, dim, *args, **kwargs):
        note(kernel, dim, kwargs.get("block_dim"), kwargs.get("device"))
        return real_launch(kernel, dim, *args, **kwargs)

    def launch_tiled(kernel, *args, **kwargs):
        note(kernel, kwargs["dim"], kwargs["block_dim"], kwargs.get("device"))
        return real_tiled(kernel, *args, **kwargs)

    monkeypatch.setattr(wp, "launch", launch)
    monkeypatch.setattr(wp, "launch_tiled", launch_tiled)
    return launched


FIRST_STEP = """
import json, sys
import pytest
from gaitspec.io import load_spec
from hgait_warp.sim.env import GaitEnv
from tests.test_gait_kernels import record_launches

spec = load_spec(sys.argv[1])
if sys.argv[2] == "randomized":
    spec = spec.model_copy(update={"randomization": spec.randomization.model_validate({"friction": [0.6, 1.0]})})
env = GaitEnv(spec, 2)
with pytest.MonkeyPatch.context() as monkeypatch:
    launched = record_launches(monkeypatch)
    env.reset()
    if env.hierarchical:
        env.step_high()
    env.step()
physics = set(env.world._physics_launches())
print(json.dumps({
    "not_preloaded": sorted(m.name for (m, _), loaded in launched.items() if not loaded),
    "preloaded_for_nothing": sorted(m.name for m, _ in physics - set(launched)),
    "spec_kernels_launched": {m.name for m in env.kernels.modules()} <= {m.name for m, _ in launched},
    "launches": len(launched),
}))
"""


@pytest.mark.slow
@pytest.mark.parametrize("randomized", ["nominal", "randomized"])
@pytest.mark.parametrize("name", ["multigait", "baseline"])
def test_the_first_env_step_compiles_nothing(name, randomized):
    """Every kernel that a reset, a high- and a low-level step launch is in a module ``GaitEnv`` loaded before
    them (on a cold cache: compiled in parallel), MuJoCo Warp's found by a dry run of its step; and every module
    that dry run found is one the step launches (none compiled for nothing). In a fresh process: in this one,
    other tests have loaded the modules already."""
    import json
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    spec = root / "specs" / f"{name}.yaml"
    out = subprocess.run(
        [sys.executable, "-c", FIRST_STEP, str(spec), randomized],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "PYTHONPATH": str(root)},
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["not_preloaded"] == [] and result["preloaded_for_nothing"] == [], result
    assert result["spec_kernels_launched"] and result["launches"] > 30, result


@pytest.mark.slow
def test_the_runner_preloads_the_modules_its_rollout_adds(monkeypatch):
    """Beyond the env step's modules (ours and MuJoCo Warp's) a training rollout launches exactly
    ``Runner.WARP_MODULES``, which ``hgait train`` hands to ``GaitEnv(preload=)`` so that a cold cache compiles
    them with the rest."""
    import sys

    from hgait_warp.sim.env import GaitEnv, step_modules
    from hgait_warp.training.runner import Runner

    spec = load_spec(Path(__file__).resolve().parents[1] / "specs" / "multigait.yaml")
    data = spec.model_dump()
    data["train"] = {**data["train"], "num_envs": 2, "rollout_steps": 10}
    spec = type(spec).model_validate(data)
    env = GaitEnv(spec, 2, preload=Runner.WARP_MODULES)
    runner = Runner(spec, env, cuda_graph=False)
    launched = record_launches(monkeypatch)
    runner.rollout()
    physics = {m.name for m, _ in env.world._physics_launches()}
    module_level = {m.name for m, _ in launched if m.name in sys.modules}
    assert module_level - set(step_modules(spec)) - physics == set(Runner.WARP_MODULES)
