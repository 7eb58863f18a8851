"""LaikagoWorld (MuJoCo Warp, Warp's CPU device) against plain MuJoCo, resets, aliasing, overflow.

The worlds of one module share Warp's compiled kernels (first run here: tens of seconds of CPU
compile, cached in ~/.cache/warp after).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch
import warp as wp

from gaitspec.models import GaitSpec
from hgait_warp.analysis.bench import physics_ceiling, world_step_rate
from hgait_warp.sim import robot as R
from hgait_warp.sim.sizing import default_sizes
from hgait_warp.sim.world import LaikagoWorld, SimulationOverflowError

STATE = (
    "base_pos base_height up_b lin_vel_w ang_vel_w lin_vel_b ang_vel_b q qd tau "
    "foot_pos foot_vel foot_contact fell diverged energy"
).split()
N = 3
CONTROL_STEPS = 13  # x 4 physics steps = 52 physics steps


def make_spec(dof: int = 8, **timing) -> GaitSpec:
    return GaitSpec.model_validate(
        {"name": "sim-test", "robot": {"dof": dof}, "timing": timing, "gaits": {"trot": {"phase": ["pi", 0, 0, "pi"]}}}
    )


def random_targets(robot, n: int, seed: int, spread: float = 0.4) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q0 = R.nominal_joint_pos(robot)
    return (q0 + rng.uniform(-spread, spread, size=(n, q0.size))).astype(np.float32)


def snapshot(world: LaikagoWorld) -> dict[str, np.ndarray]:
    return {name: arr.numpy().copy() for name, arr in world.buffers.items()}


class Reference:
    """Plain MuJoCo (float64) worlds on the same mjm, driven by the same PD law."""

    def __init__(self, world: LaikagoWorld, targets: np.ndarray):
        self.mjm, self.robot, self.targets = world.mjm, world.spec.robot, targets.astype(np.float64)
        self.data = [mujoco.MjData(self.mjm) for _ in targets]
        self.qa, self.va = R.joint_qpos_adr(self.mjm), R.joint_dof_adr(self.mjm)
        self.lim = R.torque_limits(self.robot)
        self.energy = np.zeros(len(targets))
        self.decimation = world.decimation

    def control_step(self):
        r, dt = self.robot, self.mjm.opt.timestep
        self.energy[:] = 0.0
        for i, d in enumerate(self.data):
            for _ in range(self.decimation):
                tau = np.clip(r.kp * (self.targets[i] - d.qpos[self.qa]) - r.kd * d.qvel[self.va], -self.lim, self.lim)
                self.energy[i] += np.abs(tau * d.qvel[self.va]).sum() * dt
                d.ctrl[:] = tau
                mujoco.mj_step(self.mjm, d)

    def state(self, i: int) -> dict[str, np.ndarray]:
        """The quantities LaikagoWorld reports, computed the MuJoCo way for world i."""
        m, d = self.mjm, self.data[i]
        contacts = [(c.geom1, c.geom2) for c in d.contact[: d.ncon]]  # of the last mj_step
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        rot = d.xmat[R.trunk_body_id(m)].reshape(3, 3)
        feet = R.foot_geom_ids(m)
        foot_vel = np.zeros((4, 3))
        for f, g in enumerate(feet):
            v6 = np.zeros(6)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_GEOM, g, v6, 0)  # (ang, lin), world frame
            foot_vel[f] = v6[3:]
        touching = {g for pair in contacts for g in pair}
        state = {
            "base_pos": d.qpos[:3],
            "base_height": d.qpos[2],
            "up_b": rot.T @ [0, 0, 1],
            "lin_vel_w": d.qvel[:3],
            "ang_vel_w": rot @ d.qvel[3:6],
            "lin_vel_b": rot.T @ d.qvel[:3],
            "ang_vel_b": d.qvel[3:6],
            "q": d.qpos[self.qa],
            "qd": d.qvel[self.va],
            "tau": d.ctrl.copy(),
            "foot_pos": d.geom_xpos[feet],
            "foot_vel": foot_vel,
            "foot_contact": np.array([int(g in touching) for g in feet]),
            "fell": int(bool(touching & set(R.fall_geom_ids(m).tolist()))),
            "energy": self.energy[i],
            "qpos": d.qpos,
            "qvel": d.qvel,
        }
        return {name: np.array(value, dtype=np.float64) for name, value in state.items()}  # copies, not views


def set_targets(world: LaikagoWorld, targets: np.ndarray) -> None:
    world.torch.targets.copy_(torch.from_numpy(targets))


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def spec8() -> GaitSpec:
    return make_spec(8)


@pytest.fixture(scope="module")
def nominal(spec8) -> dict[str, np.ndarray]:
    """Every buffer of a fresh world: the nominal state."""
    return snapshot(LaikagoWorld(spec8, N))


@pytest.fixture(scope="module", params=[8, 12], ids=["8dof", "12dof"])
def compared(request):
    """A Warp world and plain MuJoCo after each control step with random per-world targets."""
    spec = make_spec(request.param)
    world = LaikagoWorld(spec, N)
    targets = random_targets(spec.robot, N, seed=request.param)
    set_targets(world, targets)
    ref = Reference(world, targets)
    history = []
    for _ in range(CONTROL_STEPS):
        world.simulate()
        world.update_state()
        ref.control_step()
        history.append((snapshot(world), [ref.state(i) for i in range(N)]))
    return world, ref, history


# --------------------------------------------------------------------------- against plain MuJoCo
def test_qpos_qvel_match_plain_mujoco(compared):
    _, _, history = compared
    for step, (warp_state, ref_states) in enumerate(history):
        for i, ref in enumerate(ref_states):
            np.testing.assert_allclose(warp_state["qpos"][i], ref["qpos"], rtol=1e-3, atol=1e-3, err_msg=f"step {step}")
            np.testing.assert_allclose(warp_state["qvel"][i], ref["qvel"], rtol=1e-3, atol=1e-3, err_msg=f"step {step}")


@pytest.mark.parametrize("name", [s for s in STATE if s not in ("foot_contact", "fell", "diverged")])
def test_state_matches_plain_mujoco(compared, name):
    _, _, history = compared
    for step, (warp_state, ref_states) in enumerate(history):
        for i, ref in enumerate(ref_states):
            np.testing.assert_allclose(
                warp_state[name][i], ref[name], rtol=1e-3, atol=2e-3, err_msg=f"{name}, world {i}, step {step}"
            )


def test_contact_flags_match_mujoco_contact_list(compared):
    _, _, history = compared
    seen = set()
    for step, (warp_state, ref_states) in enumerate(history):
        for i, ref in enumerate(ref_states):
            assert warp_state["foot_contact"][i].tolist() == ref["foot_contact"].tolist(), f"world {i}, step {step}"
            assert warp_state["fell"][i] == ref["fell"]
            assert warp_state["diverged"][i] == 0
            seen.add(tuple(ref["foot_contact"]))
    assert len(seen) > 1, "the random targets should lift some feet: the test would not test the flags"


def test_up_axis_and_frames_are_consistent(compared):
    world, _, _ = compared
    up = world.torch.up_b.numpy()
    np.testing.assert_allclose(np.linalg.norm(up, axis=1), 1.0, atol=1e-5)
    # body-frame and world-frame velocities have the same length
    for a, b in (("lin_vel_w", "lin_vel_b"), ("ang_vel_w", "ang_vel_b")):
        na = np.linalg.norm(getattr(world.torch, a).numpy(), axis=1)
        nb = np.linalg.norm(getattr(world.torch, b).numpy(), axis=1)
        np.testing.assert_allclose(na, nb, rtol=1e-4, atol=1e-6)


def test_foot_velocity_is_the_derivative_of_foot_position():
    """One physics step per control step: (p(t+dt) - p(t)) / dt against the reported foot velocity
    (semi-implicit Euler moves qpos with the new qvel, so they agree to O(dt))."""
    spec = make_spec(8, control_dt=0.0025, cpg_dt=0.0125)
    world = LaikagoWorld(spec, 2)
    assert world.decimation == 1
    set_targets(world, random_targets(spec.robot, 2, seed=3, spread=0.8))
    world.update_state()
    prev = world.torch.foot_pos.numpy().copy()
    worst = 0.0
    for _ in range(20):
        world.simulate()
        world.update_state()
        pos = world.torch.foot_pos.numpy().copy()
        vel = world.torch.foot_vel.numpy()
        fd = (pos - prev) / spec.timing.sim_dt
        worst = max(worst, float(np.abs(fd - vel).max() / (1.0 + np.abs(vel).max())))
        prev = pos
    assert worst < 0.05
    assert np.abs(world.torch.foot_vel.numpy()).max() > 0.05  # the feet did move


# --------------------------------------------------------------------------- resets and NaNs
def test_fresh_world_is_the_nominal_state(nominal, spec8):
    mjm = R.laikago_model(spec8)
    for i in range(N):
        assert nominal["qpos"][i].tolist() == pytest.approx(mjm.qpos0.tolist(), abs=1e-7)
    assert not nominal["qvel"].any()
    assert nominal["targets"] == pytest.approx(np.tile(R.nominal_joint_pos(spec8.robot), (N, 1)))
    assert nominal["up_b"] == pytest.approx(np.tile([0, 0, 1], (N, 1)))
    assert nominal["base_height"] == pytest.approx(spec8.robot.base_height)
    np.testing.assert_allclose(
        nominal["foot_pos"][:, :, 2], np.tile(R.nominal_foot_height(spec8.robot), (N, 1)), atol=1e-6
    )
    for name in ("foot_vel", "lin_vel_w", "ang_vel_b", "qd", "tau", "energy", "foot_contact", "fell", "diverged"):
        assert not nominal[name].any(), name


def test_nan_world_is_flagged_reset_and_isolated(spec8, nominal):
    targets = random_targets(spec8.robot, N, seed=11)
    clean, hit = LaikagoWorld(spec8, N), LaikagoWorld(spec8, N)
    for w in (clean, hit):
        set_targets(w, targets)
        for _ in range(3):
            w.simulate()
            w.update_state()
    hit.torch.qpos[1, 2] = float("nan")  # world 1's trunk height
    for w in (clean, hit):
        w.simulate()
        w.update_state()
    assert hit.torch.diverged.tolist() == [0, 1, 0]
    assert clean.torch.diverged.tolist() == [0, 0, 0]
    for name in STATE:  # a diverged world's state is sanitized, never NaN
        assert np.isfinite(hit.buffers[name].numpy()).all(), name

    hit.reset_worlds(hit.diverged)  # the mask may be a buffer the reset itself clears
    after = snapshot(hit)
    ref = snapshot(clean)
    for name, value in after.items():
        # world 1 is back at the nominal state exactly; worlds 0 and 2 are bit-identical to a run
        # that never saw the NaN
        np.testing.assert_array_equal(value[1], nominal[name][1], err_msg=name)
        np.testing.assert_array_equal(value[[0, 2]], ref[name][[0, 2]], err_msg=name)

    # and nothing shared carries the NaN on: the next steps stay bit-identical for worlds 0 and 2,
    # and world 1 moves like a fresh world given the same targets
    fresh = LaikagoWorld(spec8, N)
    set_targets(fresh, targets)
    set_targets(hit, targets)
    for _ in range(3):
        for w in (clean, hit, fresh):
            w.simulate()
            w.update_state()
    after, ref, new = snapshot(hit), snapshot(clean), snapshot(fresh)
    for name in after:
        np.testing.assert_array_equal(after[name][[0, 2]], ref[name][[0, 2]], err_msg=name)
        np.testing.assert_allclose(after[name][1], new[name][1], rtol=1e-5, atol=1e-6, err_msg=name)
    assert not hit.torch.diverged.any()


def test_reset_leaves_unmasked_worlds_alone(spec8, nominal):
    world = LaikagoWorld(spec8, N)
    set_targets(world, random_targets(spec8.robot, N, seed=5))
    for _ in range(4):
        world.simulate()
        world.update_state()
    before = snapshot(world)
    mask = wp.array([0, 0, 1], dtype=wp.int32, device=world.device)
    world.reset_worlds(mask)
    after = snapshot(world)
    for name in after:
        np.testing.assert_array_equal(after[name][:2], before[name][:2], err_msg=name)
        np.testing.assert_array_equal(after[name][2], nominal[name][2], err_msg=name)
    assert not np.array_equal(before["qpos"][2], nominal["qpos"][2])  # the reset did something


# --------------------------------------------------------------------------- zero copy
def test_torch_views_alias_warp_memory(spec8):
    world = LaikagoWorld(spec8, 2)
    for name, arr in world.buffers.items():
        t = getattr(world.torch, name)
        assert t.data_ptr() == arr.ptr, name
        assert tuple(t.shape) == arr.numpy().shape, name
    assert world.torch.qpos.data_ptr() == world.d.qpos.ptr
    assert world.torch.foot_pos.shape == (2, 4, 3) and world.torch.foot_contact.dtype == torch.int32

    # a torch write is what the next PD kernel tracks: a far thigh target saturates its torque
    t = world.torch.targets
    ptr = t.data_ptr()
    t[0, 0] += 2.0
    world.simulate()
    assert t.data_ptr() == ptr
    lim = spec8.robot.torque_limit.thigh
    assert world.torch.tau[0, 0].item() == pytest.approx(lim)
    assert abs(world.torch.tau[1, 0].item()) < 0.5 * lim
    # and a kernel write is what the torch view reads, without fetching anything
    view = world.torch.base_height
    world.update_state()
    assert view[0].item() == pytest.approx(world.d.qpos.numpy()[0, 2])


def test_hot_loop_never_reads_back_to_the_host(spec8, monkeypatch):
    """simulate / update_state / reset_worlds may be captured in a CUDA graph: no .numpy()
    readbacks and no synchronization inside them (checked on the CPU by making both raise)."""
    world = LaikagoWorld(spec8, 2)
    mask = wp.array([1, 0], dtype=wp.int32, device=world.device)

    def forbidden(*args, **kwargs):
        raise AssertionError("host sync in the hot loop")

    monkeypatch.setattr(wp.array, "numpy", forbidden)
    monkeypatch.setattr(wp, "synchronize", forbidden)
    monkeypatch.setattr(wp, "synchronize_device", forbidden)
    for _ in range(2):
        world.simulate()
        world.update_state()
        world.reset_worlds(mask)
    monkeypatch.undo()
    assert np.isfinite(world.qpos.numpy()).all()


# --------------------------------------------------------------------------- sizes and overflow
def test_default_sizes_fit_a_fallen_robot(spec8):
    world = LaikagoWorld(spec8, 2)
    nconmax, njmax = default_sizes(world.mjm)
    assert (world.nconmax, world.njmax) == (nconmax, njmax)
    # tipped over: the trunk, hips and thighs end up on the floor
    world.torch.qpos[:, 3:7] = torch.tensor([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])
    for _ in range(40):
        world.simulate()
        world.update_state()
    assert world.torch.fell.all()
    stats = world.overflow_stats()
    assert 16 < stats["max_nefc"] <= njmax  # more than the four feet's rows, within the strict limit
    assert stats["max_nacon"] <= world.naconmax
    world.check_overflow()  # no overflow: does not raise
    assert world.overflow_stats()["max_nefc"] == 0  # the check starts a new window
    # reset the fallen worlds; an update_state before their next step must not see the old contacts
    world.reset_worlds(world.fell)
    world.update_state()
    assert not world.torch.fell.any() and not world.torch.foot_contact.any()
    world.simulate()
    world.update_state()
    assert world.torch.foot_contact.all() and not world.torch.fell.any()


def test_check_overflow_names_nconmax(spec8):
    world = LaikagoWorld(spec8, 2, nconmax=1)
    world.simulate()
    world.update_state()
    with pytest.raises(SimulationOverflowError, match=r"nconmax=\d+"):
        world.check_overflow()
    world.check_overflow()  # reported once: the next call starts over


def test_check_overflow_names_njmax(spec8):
    world = LaikagoWorld(spec8, 2, njmax=4)
    world.simulate()
    world.update_state()
    with pytest.raises(SimulationOverflowError, match=r"njmax=16") as err:
        world.check_overflow()
    assert "per-world" in str(err.value)


# --------------------------------------------------------------------------- throughput helpers
def test_throughput_helpers_run(spec8):
    ceiling = physics_ceiling(spec8, 2, device="cpu", steps=8)
    full = world_step_rate(spec8, 2, device="cpu", steps=8)
    assert math.isfinite(ceiling) and ceiling > 0
    assert math.isfinite(full) and full > 0
