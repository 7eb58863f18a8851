"""hgait play: the C-engine loop (mujoco_loop.py) against hand-computed cases and MuJoCo Warp, the
keyboard command, the viewer loop with a stand-in viewer, and the headless report."""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from gaitspec.models import GaitSpec, Robot
from hgait_warp.analysis import play as pl
from hgait_warp.sim import robot as R
from hgait_warp.sim.mujoco_loop import MujocoLaikago, pd_control_step, pd_torque, robot_obs

ROOT = Path(__file__).resolve().parents[1]
MULTIGAIT = ROOT / "results" / "multigait"


def _spec(dof: int = 8) -> GaitSpec:
    return GaitSpec.model_validate(
        {"name": "play-test", "robot": {"dof": dof}, "gaits": {"trot": {"phase": ["pi", 0, 0, "pi"]}}}
    )


# --------------------------------------------------------------------------- robot_obs
def test_robot_obs_hand_computed_pitched_trunk():
    robot = Robot(dof=8)
    m = R.laikago_model(robot)
    d = mujoco.MjData(m)
    a = 0.3  # pitch about the trunk's y axis
    d.qpos[2] = 0.41
    d.qpos[3:7] = [math.cos(a / 2), 0.0, math.sin(a / 2), 0.0]
    d.qvel[0:3] = [1.0, 0.2, -0.1]  # world frame
    d.qvel[3:6] = [0.4, -0.5, 0.6]  # body frame
    qa, da = R.joint_qpos_adr(m, robot), R.joint_dof_adr(m, robot)
    d.qpos[qa] = np.linspace(-0.5, 0.5, 8)
    d.qvel[da] = np.linspace(1.0, 2.0, 8)
    obs = robot_obs(m, d, robot)
    assert obs.dtype == np.float32 and obs.shape == (26,)
    # R = rot_y(a): R^T e_z = (-sin a, 0, cos a); R^T v = (c vx - s vz, vy, s vx + c vz)
    c, s = math.cos(a), math.sin(a)
    expected = np.concatenate(
        [
            [0.41],
            [-s, 0.0, c],
            np.linspace(-0.5, 0.5, 8),
            [c * 1.0 - s * -0.1, 0.2, s * 1.0 + c * -0.1],
            [0.4, -0.5, 0.6],
            np.linspace(1.0, 2.0, 8),
        ]
    )
    np.testing.assert_allclose(obs, expected, atol=1e-6)


def test_robot_obs_at_the_nominal_pose_12dof():
    robot = Robot(dof=12)
    m = R.laikago_model(robot)
    obs = robot_obs(m, mujoco.MjData(m), robot)
    assert obs.shape == (34,)
    expected = np.concatenate([[robot.base_height, 0, 0, 1], R.nominal_joint_pos(robot), np.zeros(18)])
    np.testing.assert_allclose(obs, expected, atol=1e-7)


def test_pd_control_step_is_the_spec_pd_law():
    spec = _spec()
    m = R.laikago_model(spec)
    d = mujoco.MjData(m)
    robot = spec.robot
    qa, da = R.joint_qpos_adr(m, robot), R.joint_dof_adr(m, robot)
    q, qd = d.qpos[qa].copy(), d.qvel[da].copy()  # the nominal pose at rest
    lim = R.torque_limits(robot)
    # kp = 100: 0.3 rad of error -> 30 N m (within 55), 0.7 rad -> 70 clipped to 55; kd * (-1 rad/s) adds 2
    targets = R.nominal_joint_pos(robot) + np.array([0.3, 0.7, -0.3, -0.7, 0.3, 0.7, -0.3, -0.7])
    tau = pd_torque(q, qd - 1.0, targets, robot.kp, robot.kd, lim)
    np.testing.assert_allclose(tau, [32.0, 55.0, -28.0, -55.0, 32.0, 55.0, -28.0, -55.0], rtol=1e-12)
    before = d.time
    energy = pd_control_step(m, d, targets, spec)
    assert d.time == pytest.approx(before + spec.timing.control_dt)
    assert energy > 0  # the joints moved under torque


def test_a_control_step_reports_each_joints_energy_summing_to_the_total():
    # per joint: sum over the physics steps of |tau_j qd_j| dt, recomputed here from the same PD law
    spec = _spec()
    a, b = MujocoLaikago(spec), MujocoLaikago(spec)
    targets = R.nominal_joint_pos(spec.robot) + 0.3
    dt = b.model.opt.timestep
    ref, ref_positive, ref_damping = np.zeros(len(targets)), np.zeros(len(targets)), np.zeros(len(targets))
    qa, da = R.joint_qpos_adr(b.model, spec.robot), R.joint_dof_adr(b.model, spec.robot)
    act = R.actuator_ids(b.model, spec.robot)
    for _ in range(spec.timing.decimation):
        q, qd = b.data.qpos[qa], b.data.qvel[da]
        tau = pd_torque(q, qd, targets, spec.robot.kp, spec.robot.kd, R.torque_limits(spec.robot))
        ref += np.abs(tau * qd) * dt
        ref_positive += np.maximum(tau * qd, 0.0) * dt
        ref_damping += spec.robot.kd * qd**2 * dt
        b.data.ctrl[act] = tau
        mujoco.mj_step(b.model, b.data)
    step = a.step(targets)
    np.testing.assert_allclose(step.joint_energy, ref, rtol=1e-12, atol=0)
    assert step.joint_energy.sum() == pytest.approx(step.energy, rel=1e-12) and step.energy > 0
    # the positive part: work done on the legs; the absorbed rest is the energy less it
    np.testing.assert_allclose(step.joint_positive_energy, ref_positive, rtol=1e-12, atol=0)
    assert np.all(step.joint_positive_energy <= step.joint_energy + 1e-15)
    np.testing.assert_allclose(step.joint_damping_energy, ref_damping, rtol=1e-12, atol=0)
    assert step.joint_damping_energy.sum() > 0


def test_substep_contacts_leave_the_physics_alone_and_match_a_hand_rolled_loop():
    # recording after every mj_step is read-only; each row is the foot test on that step's (pre-integration) state
    spec = _spec()
    a, b, c = MujocoLaikago(spec), MujocoLaikago(spec), MujocoLaikago(spec)
    targets = R.nominal_joint_pos(spec.robot) + 0.3
    h = spec.costs.contact_height
    qa, da = R.joint_qpos_adr(c.model, spec.robot), R.joint_dof_adr(c.model, spec.robot)
    act = R.actuator_ids(c.model, spec.robot)
    for _ in range(30):  # the robot drops onto its feet: contacts appear
        plain, recorded = a.step(targets), b.step(targets, substep_contact_height=h)
        hand = []
        for _ in range(spec.timing.decimation):
            q, qd = c.data.qpos[qa], c.data.qvel[da]
            c.data.ctrl[act] = pd_torque(q, qd, targets, spec.robot.kp, spec.robot.kd, R.torque_limits(spec.robot))
            mujoco.mj_step(c.model, c.data)
            hand.append(c.foot_contact(h))
        mujoco.mj_kinematics(c.model, c.data)
        assert plain.substep_contact is None and recorded.substep_contact.shape == (spec.timing.decimation, 4)
        np.testing.assert_array_equal(recorded.substep_contact, np.array(hand))
        assert np.array_equal(a.data.qpos, b.data.qpos) and plain.energy == recorded.energy
    assert recorded.substep_contact.any()


def test_a_standing_robots_feet_rest_one_radius_above_the_floor():
    # the swing apex of tools/power_by_joint.py reads foot_heights: on a robot settled on its feet each foot
    # sphere's centre sits one radius above the floor (less MuJoCo's soft penetration); joint_velocity reads the
    # joints' own dofs, in the project's order
    spec = _spec()
    robot = MujocoLaikago(spec)
    targets = R.nominal_joint_pos(spec.robot)
    for _ in range(150):  # 1.5 s: dropped onto its feet, settled
        robot.step(targets)
    radius = robot.model.geom_size[R.foot_geom_ids(robot.model), 0]
    np.testing.assert_allclose(robot.foot_heights(), radius, atol=2e-3)
    assert robot.foot_contact(spec.costs.contact_height).all()
    robot.data.qvel[R.joint_dof_adr(robot.model, spec.robot)] = np.arange(8.0)
    np.testing.assert_array_equal(robot.joint_velocity, np.arange(8.0))


def test_physics_rate_footfalls_resolve_a_phase_between_control_steps():
    # A bound at T = 0.1 s: 10 control steps of 4 physics steps. FR lands at physics step 0 of each cycle, the hind
    # legs 22 physics steps (0.55 cycle) later; each foot stays down 20 physics steps. Sampled at each control
    # step's last physics step (as the eval reads its contacts), the hind legs land 5 control steps after FR: 0.5.
    from hgait_warp.analysis import metrics

    cycles, per_cycle, decimation = 6, 40, 4
    t = np.arange(cycles * per_cycle)
    lands = {0: 0, 1: 0, 2: 22, 3: 22}
    fine = np.stack([((t - lands[leg]) % per_cycle) < 20 for leg in range(4)], axis=-1)  # (physics steps, 4)
    steps = cycles * per_cycle // decimation
    sub = fine.reshape(steps, 1, decimation, 4)
    ones = np.ones((steps, 1))
    traj = {
        "command": 1.2 * ones, "velocity": 1.2 * ones, "velocity_yz": 0 * ones, "power": 100 * ones,
        "period": 0.1 * ones, "gait": np.zeros((steps, 1), int), "alive": ones.astype(bool),
        "contact": sub[:, :, -1, :], "substep_contact": sub, "dt": 0.01, "mass": 20.0, "gravity": 9.81,
    }  # fmt: skip
    bound = [[math.pi, math.pi, 0.0, 0.0]]
    (coarse,) = metrics.summarize_by_command(traj, 0, phase_vectors=bound, debounce_steps=2)
    fine_traj = pl.physics_rate(traj)
    assert fine_traj["dt"] == pytest.approx(0.0025) and fine_traj["contact"].shape == (cycles * per_cycle, 1, 4)
    np.testing.assert_array_equal(fine_traj["contact"][:, 0], fine)
    assert fine_traj["command"].shape == (cycles * per_cycle, 1)
    (exact,) = metrics.summarize_by_command(fine_traj, 0, phase_vectors=bound, debounce_steps=8)
    np.testing.assert_allclose(coarse["footfall_phase"], [0.0, 0.0, 0.5, 0.5], atol=1e-9)
    np.testing.assert_allclose(exact["footfall_phase"], [0.0, 0.0, 0.55, 0.55], atol=1e-9)
    assert exact["fidelity_error_max"] == pytest.approx(0.05) and exact["stride_period"] == pytest.approx(0.1)


def test_perturbations_change_the_model_and_pushes_the_velocity():
    spec = _spec()
    plain = MujocoLaikago(spec)
    robot = MujocoLaikago(spec, friction=0.3, mass_scale=1.5)
    trunk = R.trunk_body_id(robot.model)
    assert np.all(robot.model.geom_friction[:, 0] == 0.3)
    assert robot.model.body_mass[trunk] == pytest.approx(1.5 * plain.model.body_mass[trunk])
    np.testing.assert_allclose(robot.model.body_inertia[trunk], 1.5 * plain.model.body_inertia[trunk])
    v0 = robot.data.qvel[:3].copy()
    robot.kick(np.array([0.0, 0.5, 0.0]))
    np.testing.assert_allclose(robot.data.qvel[:3] - v0, [0.0, 0.5, 0.0])
    pushes = pl.Pushes(velocity=5.0, every=0.5)
    times = [i for i in range(200) if pushes.at(i, 0.01) is not None]
    assert times == [50, 100, 150]
    assert abs(pushes.at(50, 0.01)[1]) == 5.0 and pushes.at(50, 0.01)[1] == -pushes.at(100, 0.01)[1]  # alternating


@pytest.mark.slow
@pytest.mark.parametrize("dof", [8, 12])
def test_c_engine_loop_matches_mujoco_warp_world(dof):
    """The same joint targets through our C-engine control step and LaikagoWorld.simulate: the
    states agree to float32 precision over a few control steps, and robot_obs is the Warp kernel's."""
    import torch

    from hgait_warp.sim.env import GaitEnv

    spec = _spec(dof)
    env = GaitEnv(spec, 1, device="cpu")
    world = env.world
    c = MujocoLaikago(spec)
    rng = np.random.default_rng(0)
    q0 = R.nominal_joint_pos(spec.robot)
    for step in range(8):
        targets = (q0 + rng.uniform(-0.3, 0.3, q0.size)).astype(np.float32)
        world.torch.targets.copy_(torch.from_numpy(targets)[None])
        world.simulate()
        world.update_state()
        result = c.step(targets.astype(np.float64))
        np.testing.assert_allclose(c.data.qpos, world.torch.qpos[0].numpy(), atol=2e-4, err_msg=f"step {step}")
        np.testing.assert_allclose(c.data.qvel, world.torch.qvel[0].numpy(), atol=2e-2, err_msg=f"step {step}")
        assert result.energy * 1 == pytest.approx(float(world.torch.energy[0]), rel=1e-2, abs=1e-3)
        assert result.fell == bool(world.torch.fell[0])
        # robot_obs of the Warp world's own state = the observation kernel's robot part
        d = mujoco.MjData(c.model)
        d.qpos[:], d.qvel[:] = world.torch.qpos[0].numpy(), world.torch.qvel[0].numpy()
        env.observe()
        n = env.constants.num_obs_robot
        np.testing.assert_allclose(robot_obs(c.model, d), env.torch.obs[0, :n].numpy(), atol=1e-5)


# --------------------------------------------------------------------------- command control
def test_key_callback_changes_the_command_and_clamps():
    control = pl.CommandControl(pl.steps_profile([0.3, 0.9], hold=1.0), lo=0.1, hi=1.5)
    assert control.at(0.5) == 0.3 and control.at(1.5) == 0.9
    control.key(pl.KEY_UP)
    assert control.at(1.5) == pytest.approx(1.0)
    assert control.at(5.0) == pytest.approx(1.0)  # the keyboard holds it now, the profile is off
    control.key(pl.KEY_DOWN)
    control.key(pl.KEY_MINUS)
    assert control.at(0.0) == pytest.approx(0.8)
    control.key(ord("A"))  # other keys are the viewer's own
    assert control.at(0.0) == pytest.approx(0.8)
    for _ in range(30):
        control.key(pl.KEY_KP_ADD)
    assert control.at(0.0) == pytest.approx(1.5)


def test_sweep_profile_holds_ramps_holds():
    f = pl.sweep_profile(12.0)
    assert f(0.5) == 0.3 and f(11.5) == 1.5
    assert f(6.0) == pytest.approx(0.3 + 1.2 * 5.0 / 10.0)


# --------------------------------------------------------------------------- the shipped controller
@pytest.fixture(scope="module")
def multigait():
    from hgait_warp.analysis.evaluate import load

    return load(MULTIGAIT, "cpu")


def test_shipped_multigait_walks_its_gait_in_the_c_engine(multigait):
    controller, spec = multigait
    player = pl.Player(controller, spec)
    traj = pl.rollout(player, 0.6, 2.0)
    assert traj["alive"].all()
    warp = {r["command"]: r for r in json.loads((MULTIGAIT / "eval.json").read_text())["per_command"]}[0.6]
    late = slice(100, None)
    assert np.nanmean(traj["velocity"][late]) == pytest.approx(0.6, abs=0.1)
    assert np.nanmean(traj["period"][late]) == pytest.approx(warp["period"], abs=0.01)
    assert set(traj["gait"][late, 0].tolist()) == {spec.gait_names.index("pace")}


class FakeViewer:
    """mujoco.viewer's passive Handle, as far as run_viewer uses it; presses ``keys`` at given syncs."""

    def __init__(self, key_callback, keys: dict[int, int], stop_after: int):
        self.key_callback, self.keys, self.stop_after = key_callback, keys, stop_after
        self.syncs, self.texts = 0, []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def is_running(self) -> bool:
        return self.syncs < self.stop_after

    def lock(self):
        return contextlib.nullcontext()

    def set_texts(self, texts):
        self.texts.append(texts)

    def sync(self):
        self.syncs += 1
        if self.syncs in self.keys:
            self.key_callback(self.keys[self.syncs])


def test_viewer_loop_with_a_stand_in_viewer_takes_keys(multigait):
    controller, spec = multigait
    player = pl.Player(controller, spec)
    control = pl.CommandControl(pl.steps_profile([0.6], hold=10.0), *spec.command.velocity)
    seen, viewers = [], []
    step = player.step
    player.step = lambda command: (seen.append(command), step(command))[1]

    def launch(model, data, key_callback):
        assert model is player.model and data is player.data
        viewers.append(FakeViewer(key_callback, {10: pl.KEY_UP, 20: pl.KEY_UP}, stop_after=30))
        return viewers[0]

    lines = []
    steps = pl.run_viewer(player, control, launch=launch, realtime=False, on_status=lines.append)
    assert steps == 30
    assert seen[:10] == [0.6] * 10
    assert seen[10:20] == [pytest.approx(0.7)] * 10 and seen[20:] == [pytest.approx(0.8)] * 10
    _, _, labels, values = viewers[0].texts[-1]
    shown = dict(zip(labels.splitlines(), values.splitlines()))
    assert shown["v*"] == "0.80 m/s" and shown["gait"] == "pace" and shown["T"].startswith("0.")
    assert lines and "v* " in lines[-1]


def _display_or_skip() -> dict:
    if os.environ.get("DISPLAY"):
        return {}
    if shutil.which("xvfb-run") is None:
        pytest.skip("no display and no xvfb-run")
    return {"xvfb": True}


@pytest.mark.slow
def test_real_viewer_opens_under_a_display():
    how = _display_or_skip()
    code = (
        "import sys; from hgait_warp.analysis.evaluate import load; from hgait_warp.analysis import play as pl;"
        f"c, s = load({str(MULTIGAIT)!r}, 'cpu'); p = pl.Player(c, s);"
        "k = pl.CommandControl(pl.steps_profile([0.6], 10.0), *s.command.velocity);"
        "n = pl.run_viewer(p, k, seconds=0.3, realtime=False); print('steps', n)"
    )
    cmd = [sys.executable, "-c", code]
    if how.get("xvfb"):
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24 +extension GLX +render -noreset"] + cmd
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "glfw", "LIBGL_ALWAYS_SOFTWARE": "1"}
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "steps 30" in out.stdout


def test_cli_headless_json_is_the_whole_stdout(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "cli",
            "play",
            str(MULTIGAIT),
            "--headless",
            "--json",
            "--seconds",
            "2.5",
            "--warmup",
            "2",
            "--command",
            "0.3,0.9",
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads(out.stdout)
    assert [r["command"] for r in report["per_command"]] == [0.3, 0.9]
    row = report["per_command"][0]
    assert row["mujoco"]["fall_rate"] == 0.0 and row["warp"]["tracking_error"] is not None
    assert row["difference"]["tracking_error"] == pytest.approx(
        row["mujoco"]["tracking_error"] - row["warp"]["tracking_error"]
    )
    assert report["eval_settings"]["envs_per_command"] == 128


def test_cli_bad_options_are_one_line_errors():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(ROOT)
    out = subprocess.run(
        [sys.executable, "-m", "cli", "play", str(MULTIGAIT)], capture_output=True, text=True, env=env, timeout=120
    )
    assert out.returncode == 2 and "--headless" in out.stderr and "xvfb-run" in out.stderr
    for args, needle in (
        (["--profile", "zigzag"], "--profile"),
        (["--command", "fast"], "--command"),
        (["--json"], "--json needs --headless"),
    ):
        out = subprocess.run(
            [sys.executable, "-m", "cli", "play", str(MULTIGAIT), *args],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        assert out.returncode == 2 and needle in out.stderr and "Traceback" not in out.stderr


def test_headless_sweep_alone(multigait):
    controller, spec = multigait
    result = pl.sim_to_sim(pl.Player(controller, spec), [], 3.0, sweep_seconds=3.0)
    assert result["per_command"] == []
    assert result["sweep"]["falls"] == 0 and 0 < result["sweep"]["tracking_error"] < 0.3


def _readme_block(needle: str) -> str:
    import re

    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    (block,) = [b for b in blocks if needle in b]
    return block


def test_readme_mujoco_loop_walks(monkeypatch):
    monkeypatch.chdir(ROOT)
    scope: dict = {}
    exec(compile(_readme_block("robot_obs(model, data)"), "README.md", "exec"), scope)
    data = scope["data"]
    assert data.qpos[2] > 0.3 and data.qpos[0] > 2.0  # standing, and 5 s at 0.8 m/s went forward


def test_readme_onnxruntime_example_runs(tmp_path, monkeypatch):
    from hgait_warp.training.onnx_export import export_file

    (tmp_path / "results" / "multigait").mkdir(parents=True)
    export_file(MULTIGAIT / "controller.pt", tmp_path / "results" / "multigait" / "controller.onnx")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(_readme_block("onnxruntime as ort"), "README.md", "exec"), scope)
    assert scope["targets"].shape == (1, 8) and scope["state"]["n"].tolist() == [1]
    assert json.loads(scope["meta"]["joint_names"])[0] == "FR_thigh_joint"
