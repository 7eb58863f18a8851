"""Domain randomisation and perturbations: the spec section, the per-world draws in MuJoCo Warp (against
plain MuJoCo in float64 with the drawn robot), latency, pushes and observation noise."""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
import warp as wp

from gaitspec.io import SpecError, dump_spec, load_spec, spec_from_yaml
from gaitspec.models import GaitSpec
from gaitspec.randomization import Randomization
from hgait_warp.sim import robot as R
from hgait_warp.sim.randomization import SAMPLED
from hgait_warp.sim.world import LaikagoWorld

ROOT = Path(__file__).resolve().parents[1]
BASE = "name: r\ngaits: {trot: {phase: [pi, 0, 0, pi]}}\n"
COL = {name: i for i, name in enumerate(SAMPLED)}
WIDE = {
    "friction": [0.3, 1.2],
    "trunk_mass_scale": [0.8, 1.4],
    "trunk_com_offset": [[-0.05, 0.05], [-0.02, 0.02], [-0.01, 0.01]],
    "motor_strength": [0.8, 1.2],
    "kp_scale": [0.7, 1.3],
    "kd_scale": [0.5, 1.5],
    "latency": [0, 3],
}


def make_spec(randomization: dict, **timing) -> GaitSpec:
    return GaitSpec.model_validate(
        {
            "name": "rand-test",
            "timing": timing,
            "gaits": {"trot": {"phase": ["pi", 0, 0, "pi"]}},
            "randomization": randomization,
        }
    )


# --------------------------------------------------------------------------- the spec
def test_off_by_default_and_out_of_the_hash():
    for run in ("multigait", "baseline"):  # shipped runs keep the hash their provenance records
        spec = load_spec(ROOT / "results" / run / "spec.yaml")
        assert spec.randomization == Randomization() and not spec.randomization.active
        assert spec.hash() == json.loads((ROOT / "results" / run / "provenance.json").read_text())["spec_hash"]
    pushed = spec.model_copy(update={"randomization": Randomization(pushes={"interval": 3.0})})
    assert pushed.hash() != spec.hash()


def test_round_trips_through_yaml():
    spec = make_spec(
        {**WIDE, "pushes": {"interval": 2.0, "velocity": [0.1, 0.4]}, "observation_noise": {"joint_vel": 1.5}}
    )
    assert spec_from_yaml(dump_spec(spec)) == spec


@pytest.mark.parametrize(
    "section, field, words",
    [
        ("{friction: [1.0, 0.5]}", "randomization.friction", "range is empty"),
        ("{friction: [0, 1]}", "randomization.friction", "above 0"),
        ("{trunk_mass_scale: [-1, 1]}", "randomization.trunk_mass_scale", "above 0"),
        ("{motor_strength: [1.2, 1.1]}", "randomization.motor_strength", "range is empty"),
        ("{kd_scale: [0, 1]}", "randomization.kd_scale", "above 0"),
        ("{latency: [3, 1]}", "randomization.latency", "range is empty"),
        ("{latency: [0, 99]}", "randomization.latency.1", "<= 16"),
        ("{trunk_com_offset: [[0, 0.5], [0, 0], [0, 0]]}", "randomization.trunk_com_offset.0", "at most 0.2"),
        ("{pushes: {interval: 0.013}}", "randomization.pushes.interval", "multiple of timing.control_dt"),
        ("{pushes: {velocity: [0.5, 0.2]}}", "randomization.pushes.velocity", "range is empty"),
        ("{observation_noise: {joint_pos: -1}}", "randomization.observation_noise.joint_pos", ">= 0"),
        ("{friction: [.nan, 1]}", "randomization.friction", "finite"),
    ],
)
def test_invalid_ranges_are_spec_errors_with_field_paths(section, field, words):
    with pytest.raises(SpecError) as info:
        spec_from_yaml(BASE + f"randomization: {section}\n")
    assert [p.field for p in info.value.problems] == [field]
    assert words in info.value.problems[0].message


# --------------------------------------------------------------------------- draws
@pytest.mark.slow
def test_draws_follow_the_ranges_and_the_seed():
    spec = make_spec(WIDE)
    n = 64
    world = LaikagoWorld(spec, n, seed=3)
    sampled, latency = (
        world.domain.sampled.numpy().copy(),
        world.domain.latency.numpy().copy(),
    )  # (CPU: .numpy() is a view)
    com = WIDE["trunk_com_offset"]
    ranges = [
        WIDE["friction"],
        WIDE["trunk_mass_scale"],
        *com,
        WIDE["motor_strength"],
        WIDE["kp_scale"],
        WIDE["kd_scale"],
    ]
    for c, (lo, hi) in enumerate(ranges):
        x = sampled[:, c]
        assert lo <= x.min() and x.max() <= hi, SAMPLED[c]
        # U(lo, hi) over 64 worlds: the mean within 4 standard errors, the range well covered
        assert abs(x.mean() - (lo + hi) / 2) < 4 * (hi - lo) / np.sqrt(12 * n), SAMPLED[c]
        assert x.max() - x.min() > 0.8 * (hi - lo), SAMPLED[c]
    assert set(latency.tolist()) == {0, 1, 2, 3}
    # columns are independent draws (a shared draw would make them perfectly correlated)
    corr = np.corrcoef(sampled.T)
    assert np.abs(corr[np.triu_indices(len(SAMPLED), 1)]).max() < 0.5
    # reproducible from the seed, different under another
    again = LaikagoWorld(spec, n, seed=3).domain.sampled.numpy()
    other = LaikagoWorld(spec, n, seed=4).domain.sampled.numpy()
    np.testing.assert_array_equal(again, sampled)
    assert not np.allclose(other, sampled)
    # a reset draws anew for the masked worlds only
    mask = np.zeros(n, dtype=np.int32)
    mask[::2] = 1
    world.reset_worlds(wp.array(mask, dtype=int, device=world.device))
    redrawn = world.domain.sampled.numpy()
    np.testing.assert_array_equal(redrawn[1::2], sampled[1::2])
    assert (redrawn[::2] != sampled[::2]).all()


@pytest.mark.slow
def test_model_fields_hold_each_worlds_draw():
    spec = make_spec(WIDE)
    world = LaikagoWorld(spec, 8, seed=5)
    m, mjm, s = world.m, world.mjm, world.domain.sampled.numpy()
    trunk = R.trunk_body_id(mjm)
    friction = m.geom_friction.numpy()
    assert friction.shape == (8, mjm.ngeom, 3)
    np.testing.assert_allclose(friction[:, :, 0], np.repeat(s[:, COL["friction"], None], mjm.ngeom, 1), rtol=1e-6)
    np.testing.assert_allclose(
        friction[:, :, 1:], np.broadcast_to(mjm.geom_friction[:, 1:], (8, mjm.ngeom, 2)), rtol=1e-6
    )
    scale = s[:, COL["trunk_mass_scale"]]
    np.testing.assert_allclose(m.body_mass.numpy()[:, trunk], mjm.body_mass[trunk] * scale, rtol=1e-6)
    np.testing.assert_allclose(m.body_inertia.numpy()[:, trunk], mjm.body_inertia[trunk] * scale[:, None], rtol=1e-6)
    added = mjm.body_mass[trunk] * (scale - 1)
    np.testing.assert_allclose(m.body_subtreemass.numpy()[:, 0], mjm.body_subtreemass[0] + added, rtol=1e-5)
    np.testing.assert_allclose(m.body_subtreemass.numpy()[:, trunk], mjm.body_subtreemass[trunk] + added, rtol=1e-5)
    offset = s[:, COL["com_x"] : COL["com_z"] + 1]
    np.testing.assert_allclose(m.body_ipos.numpy()[:, trunk], mjm.body_ipos[trunk] + offset, rtol=1e-5, atol=1e-7)
    legs = [b for b in range(mjm.nbody) if b != trunk]
    np.testing.assert_array_equal(
        m.body_mass.numpy()[:, legs], np.broadcast_to(mjm.body_mass[legs], (8, len(legs))).astype(np.float32)
    )


def test_off_keeps_one_shared_model_row():
    world = LaikagoWorld(make_spec({}), 3)
    for name in ("geom_friction", "body_mass", "body_subtreemass", "body_inertia", "body_ipos"):
        assert getattr(world.m, name).shape[0] == 1, name
    np.testing.assert_array_equal(world.domain.sampled.numpy()[:, COL["kp_scale"]], 1.0)
    assert world.domain.state_arrays() == {}


class DrawnReference:
    """Plain MuJoCo (float64), one model per world built with that world's drawn friction, trunk mass,
    inertia and CoM, and the PD law with its gains, strength and latency (targets of k physics steps ago)."""

    def __init__(self, world: LaikagoWorld, targets: np.ndarray):
        s, trunk = world.domain.sampled.numpy().astype(np.float64), R.trunk_body_id(world.mjm)
        self.models, self.data, self.pd, self.history = [], [], [], []
        q0 = R.nominal_joint_pos(world.spec.robot)
        for i in range(world.num_envs):
            mjm = R.laikago_model(world.spec)
            mjm.geom_friction[:, 0] = s[i, COL["friction"]]
            added = mjm.body_mass[trunk] * (s[i, COL["trunk_mass_scale"]] - 1)
            mjm.body_mass[trunk] *= s[i, COL["trunk_mass_scale"]]
            mjm.body_inertia[trunk] *= s[i, COL["trunk_mass_scale"]]
            mjm.body_subtreemass[[0, trunk]] += added
            mjm.body_ipos[trunk] += s[i, COL["com_x"] : COL["com_z"] + 1]
            self.models.append(mjm)
            self.data.append(mujoco.MjData(mjm))
            r = world.spec.robot
            self.pd.append((r.kp * s[i, COL["kp_scale"]], r.kd * s[i, COL["kd_scale"]], s[i, COL["motor_strength"]]))
            k = int(world.domain.latency.numpy()[i])
            self.history.append(deque([q0.astype(np.float64)] * k, maxlen=k + 1))
        self.targets, self.decimation = targets.astype(np.float64), world.decimation
        self.qa, self.va = R.joint_qpos_adr(world.mjm), R.joint_dof_adr(world.mjm)
        self.lim = R.torque_limits(world.spec.robot)

    def control_step(self):
        for i, (mjm, d) in enumerate(zip(self.models, self.data)):
            kp, kd, strength = self.pd[i]
            for _ in range(self.decimation):
                self.history[i].append(self.targets[i])
                late = self.history[i][0]
                tau = strength * (kp * (late - d.qpos[self.qa]) - kd * d.qvel[self.va])
                d.ctrl[:] = np.clip(tau, -strength * self.lim, strength * self.lim)
                mujoco.mj_step(mjm, d)


@pytest.mark.slow
def test_each_world_simulates_its_drawn_robot():
    """Every world's trajectory is plain MuJoCo's with that world's friction, mass, CoM, gains, strength
    and latency, and far from the nominal robot's (so the draws are not just stored but simulated)."""
    spec = make_spec(WIDE)
    n = 3
    world = LaikagoWorld(spec, n, seed=11)
    rng = np.random.default_rng(0)
    targets = (R.nominal_joint_pos(spec.robot) + rng.uniform(-0.4, 0.4, (n, world.nj))).astype(np.float32)
    world.torch.targets.copy_(torch.from_numpy(targets))
    ref = DrawnReference(world, targets)
    nominal = LaikagoWorld(make_spec({}), n)
    nominal.torch.targets.copy_(torch.from_numpy(targets))
    far = 0.0
    for step in range(13):
        world.simulate()
        world.update_state()
        nominal.simulate()
        ref.control_step()
        qpos = world.qpos.numpy()
        for i in range(n):
            np.testing.assert_allclose(
                qpos[i], ref.data[i].qpos, rtol=1e-3, atol=1e-3, err_msg=f"world {i}, step {step}"
            )
            far = max(far, np.abs(nominal.qpos.numpy()[i] - ref.data[i].qpos).max())
    assert far > 2e-2


@pytest.mark.slow
@pytest.mark.parametrize("latency", [(0, 0), (2, 2), (0, 3)])
def test_latency_delays_the_applied_target_by_its_physics_steps(latency):
    """With one physics step per control step, the PD torque of step c acts on the target of step c - k."""
    spec = make_spec({"latency": list(latency), "kp_scale": [0.8, 1.2]}, control_dt=0.0025, cpg_dt=0.0125)
    n = 4
    world = LaikagoWorld(spec, n, seed=2)
    assert world.decimation == 1
    k = world.domain.latency.numpy()
    kp = spec.robot.kp * world.domain.sampled.numpy()[:, COL["kp_scale"]]
    lim = R.torque_limits(spec.robot)
    q0 = R.nominal_joint_pos(spec.robot)
    rng = np.random.default_rng(1)
    sent = []
    for step in range(8):
        target = (q0 + rng.uniform(-0.05, 0.05, (n, world.nj))).astype(np.float32)
        sent.append(target)
        world.torch.targets.copy_(torch.from_numpy(target))
        q, qd = world.q.numpy().copy(), world.qd.numpy().copy()  # the state this physics step starts from
        world.simulate()
        world.update_state()
        tau = world.tau.numpy()
        for i in range(n):
            late = sent[step - k[i]][i] if step >= k[i] else q0
            expected = np.clip(kp[i] * (late - q[i]) - spec.robot.kd * qd[i], -lim, lim)
            np.testing.assert_allclose(
                tau[i], expected, rtol=1e-4, atol=1e-3, err_msg=f"world {i} (k={k[i]}), step {step}"
            )
    if latency == (0, 3):
        assert len(set(k.tolist())) > 1


# --------------------------------------------------------------------------- pushes
@pytest.mark.slow
def test_each_world_can_be_held_to_its_own_condition():
    # robustness curves run every condition in one rollout: world w draws from conditions[w], not the spec
    from hgait_warp.analysis import robustness as robust

    conds = [
        robust.conditions(friction=0.3),
        robust.conditions(mass_scale=1.4),
        robust.conditions(push=0.75),
        robust.conditions(latency=4),
        robust.conditions(),
    ]
    spec = make_spec(robust.covering(conds).model_dump())
    world = LaikagoWorld(spec, len(conds), seed=5)
    d = world.domain
    d.hold_per_world(conds)
    d.reset(wp.ones(len(conds), dtype=int, device=world.device))
    s, trunk = d.sampled.numpy(), R.trunk_body_id(world.mjm)
    np.testing.assert_allclose(s[:, COL["friction"]], [0.3, 0.8, 0.8, 0.8, 0.8], rtol=1e-6)
    np.testing.assert_allclose(world.m.geom_friction.numpy()[:, 0, 0], [0.3, 0.8, 0.8, 0.8, 0.8], rtol=1e-6)
    np.testing.assert_allclose(s[:, COL["trunk_mass_scale"]], [1, 1.4, 1, 1, 1], rtol=1e-6)
    np.testing.assert_allclose(
        world.m.body_mass.numpy()[:, trunk], world.mjm.body_mass[trunk] * np.array([1, 1.4, 1, 1, 1]), rtol=1e-6
    )
    np.testing.assert_array_equal(d.latency.numpy(), [0, 0, 0, 4, 0])
    step = wp.full(len(conds), round(robust.PUSH_INTERVAL / spec.timing.control_dt), dtype=int, device=world.device)
    d.push(step, world.qvel, spec.timing.control_dt)
    np.testing.assert_allclose(np.linalg.norm(d.kick.numpy()[:, :2], axis=1), [0, 0, 0.75, 0, 0], atol=1e-6)
    with pytest.raises(ValueError, match="3 conditions for 5 worlds"):
        d.hold_per_world(conds[:3])


def test_a_push_adds_the_drawn_kick_to_the_trunk_velocity():
    spec = make_spec({"pushes": {"interval": 0.02, "velocity": [0.3, 0.6]}})  # every 2 control steps
    n = 256
    world = LaikagoWorld(spec, n, seed=7)
    d = world.domain
    rng = np.random.default_rng(0)
    world.qvel.assign(wp.array(rng.normal(size=world.qvel.shape).astype(np.float32), dtype=float, device=world.device))
    step = wp.zeros(n, dtype=int, device=world.device)
    for n_step, due in ((0, False), (1, False), (2, True), (3, False), (4, True)):
        step.fill_(n_step)
        before, kick_before = world.qvel.numpy().copy(), d.kick.numpy().copy()
        d.push(step, world.qvel, spec.timing.control_dt)
        after, kick = world.qvel.numpy(), d.kick.numpy()
        if not due:
            np.testing.assert_array_equal(after, before)
            np.testing.assert_array_equal(kick, kick_before)
            continue
        np.testing.assert_allclose(after[:, :3] - before[:, :3], kick, atol=1e-6)
        np.testing.assert_array_equal(after[:, 3:], before[:, 3:])  # only the trunk's linear velocity
        speed = np.linalg.norm(kick[:, :2], axis=1)
        assert kick[:, 2].max() == 0 and 0.3 - 1e-6 <= speed.min() and speed.max() <= 0.6 + 1e-6
        assert abs(speed.mean() - 0.45) < 0.03
        direction = kick[:, :2] / speed[:, None]
        assert np.linalg.norm(direction.mean(0)) < 0.2  # uniform over the circle
        assert not np.allclose(kick, kick_before)  # a new draw each push


@pytest.mark.slow
def test_env_pushes_on_its_interval():
    from hgait_warp.sim.env import GaitEnv

    spec = make_spec({"pushes": {"interval": 0.02, "velocity": [0.5, 0.5]}})
    env = GaitEnv(spec, 2)
    for _ in range(5):  # episode steps 0..4 begin: pushes at 2 and 4
        env.step(torch.zeros(2, env.num_actions))
    np.testing.assert_array_equal(env.world.domain.pushes.numpy(), [2, 2])
    np.testing.assert_allclose(np.linalg.norm(env.world.domain.kick.numpy(), axis=1), 0.5, rtol=1e-5)


# --------------------------------------------------------------------------- observation noise
@pytest.mark.slow
def test_observation_noise_has_the_stated_spread():
    from hgait_warp.sim.env import GaitEnv

    noise = {"base_height": 0.01, "up": 0.05, "joint_pos": 0.02, "lin_vel": 0.1, "ang_vel": 0.2, "joint_vel": 1.5}
    spec = make_spec({"observation_noise": noise})
    n = 64
    env = GaitEnv(spec, n)
    kn = env.kernels
    nj = env.world.nj
    groups = {
        "base_height": [0],
        "up": [1, 2, 3],
        "joint_pos": list(range(4, 4 + nj)),
        "lin_vel": list(range(4 + nj, 7 + nj)),
        "ang_vel": list(range(7 + nj, 10 + nj)),
        "joint_vel": list(range(10 + nj, 10 + 2 * nj)),
    }
    diffs = []
    for _ in range(20):
        env.observe()
        noisy = env.torch.obs.clone()
        b, w = env.buf, env.world
        wp.launch(
            kn.observe_low,
            dim=n,
            inputs=[w.qpos, w.qvel, b.command, b.step, b.freq, b.psi, b.offset, b.gait],
            outputs=[b.obs],
            device=env.device,
        )
        diffs.append((noisy - env.torch.obs).numpy())
    diff = np.concatenate(diffs)
    for name, cols in groups.items():
        x = diff[:, cols].ravel()
        assert abs(x.std() - noise[name]) < 0.08 * noise[name], name
        assert abs(x.mean()) < 4 * noise[name] / np.sqrt(x.size), name
    np.testing.assert_array_equal(diff[:, env.constants.num_obs_robot :], 0.0)  # the CPG's own part is exact
    cross = np.corrcoef(diff[:, : env.constants.num_obs_robot].T)
    assert np.abs(cross[np.triu_indices(cross.shape[0], 1)]).max() < 0.2  # independent entries


# --------------------------------------------------------------------------- the hot loop, checkpoints
@pytest.mark.slow
def test_randomised_env_step_never_reads_back_and_resumes_exactly(monkeypatch):
    from hgait_warp.sim.env import GaitEnv

    spec = make_spec(
        {**WIDE, "pushes": {"interval": 0.02, "velocity": [0.2, 0.4]}, "observation_noise": {"joint_vel": 0.5}}
    )
    env = GaitEnv(spec, 3)
    env.world.reset_worlds(env.buf.all_envs)

    def forbidden(*args, **kwargs):
        raise AssertionError("host sync in the hot loop")

    monkeypatch.setattr(wp.array, "numpy", forbidden)
    monkeypatch.setattr(wp, "synchronize", forbidden)
    monkeypatch.setattr(wp, "synchronize_device", forbidden)
    for _ in range(3):
        env.step(torch.zeros(3, env.num_actions))
    monkeypatch.undo()
    state = env.state_dict()
    assert {"domain.sampled", "domain.model.geom_friction", "domain.ring"} <= set(state)
    twin = GaitEnv(spec, 3)  # the same seed: its own draws at construction, replaced by the loaded ones
    twin.load_state_dict(state)
    for _ in range(3):
        env.step(torch.zeros(3, env.num_actions))
        twin.step(torch.zeros(3, env.num_actions))
    np.testing.assert_array_equal(twin.world.qpos.numpy(), env.world.qpos.numpy())
    np.testing.assert_array_equal(twin.torch.obs.numpy(), env.torch.obs.numpy())
    np.testing.assert_array_equal(twin.world.domain.sampled.numpy(), env.world.domain.sampled.numpy())
