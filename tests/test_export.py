"""The exported TorchScript controller against the training code it was exported from.

``act_low`` / ``act_high`` must be the learners' deterministic actions, and ``step`` — the CPG
logic re-implemented in torch for use outside the simulator — must drive the robot exactly like the
env's Warp kernels: the same joint targets, step after step, through a command change that switches
the gait (a jump, or a smooth transition) in the middle of a CPG window.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import warp as wp

from gaitspec.io import load_spec, spec_from_yaml
from hgait_warp.sim.env import GaitEnv
from hgait_warp.training.export import export_controller, load_controller
from hgait_warp.training.runner import Runner

wp.config.quiet = True
SPECS = Path(__file__).resolve().parents[1] / "specs"
N = 8
STEPS = 20  # four CPG windows
SWITCH_AT = 7  # the commands change after this many low-level steps (mid-window)
ATOL = 1e-5


def make_spec(name: str):
    base, _, variant = name.partition("@")
    variants = variant.split("+")
    spec = load_spec(SPECS / f"{base}.yaml")
    data = spec.model_dump()
    data["train"] = {**data["train"], "num_envs": N, "rollout_steps": 10}
    if "12dof" in variants:  # hips actuated: the low level also outputs four hip targets
        data["robot"] = {**data["robot"], "dof": 12}
    if "command" in variants:  # the low level also observes the command, after the one-hot gait code
        data["policy"] = {**data["policy"], "low_observes_command": True}
    if "cpg-options" in variants:  # the CPG policy a monotone net, which the file must rebuild as one; A floored
        data["policy"]["high"] = {**data["policy"]["high"], "monotone": "decreasing"}
        data["cpg"] = {**data["cpg"], "amplitude_min": 0.3}
    return type(spec).model_validate(data)


@pytest.fixture(
    scope="module", params=["trot", "multigait", "multigait-smooth@12dof+command", "baseline", "trot@cpg-options"]
)
def exported(request, tmp_path_factory):
    spec = make_spec(request.param)
    runner = Runner(spec, GaitEnv(spec, N, "cpu"))
    runner.step()  # one iteration: a normaliser with real statistics, parameters off their init
    path = export_controller(runner, tmp_path_factory.mktemp(request.param.replace("@", "-")) / "controller.pt")
    controller, spec_yaml = load_controller(path)
    return runner, controller, spec_yaml


def test_the_file_carries_its_spec(exported):
    runner, _, spec_yaml = exported
    assert spec_from_yaml(spec_yaml) == runner.spec


def test_act_low_is_the_low_level_mean(exported):
    runner, controller, _ = exported
    obs = runner.env.torch.obs.clone()
    obs_spread = obs + 0.3 * torch.randn(obs.shape, generator=torch.Generator().manual_seed(0))
    for x in (obs, obs_spread):
        torch.testing.assert_close(controller.act_low(x), runner.low.act_inference(x), rtol=0, atol=ATOL)


def test_act_high_is_the_clamped_high_level_mean(exported):
    runner, controller, _ = exported
    if runner.high is None:
        pytest.skip("the end-to-end controller has no high level")
    lo, hi = runner.spec.cpg.period
    command = torch.linspace(-1.0, 3.0, 41).unsqueeze(1)  # beyond the command range: the clamp shows
    expected = runner.high.act_inference(command).clamp(lo, hi)
    torch.testing.assert_close(controller.act_high(command), expected, rtol=0, atol=ATOL)
    torch.testing.assert_close(
        controller.act_high(runner.env.torch.obs_high),
        runner.high.act_inference(runner.env.torch.obs_high).clamp(lo, hi),
        rtol=0,
        atol=ATOL,
    )


def test_a_monotone_cpg_policy_exports_as_one(exported):
    runner, controller, _ = exported
    if runner.high is None or runner.spec.policy.high.monotone == "none":
        pytest.skip("no monotone CPG policy")
    command = torch.linspace(-3.0, 5.0, 801).unsqueeze(1)
    period = controller.act_high(command).squeeze(1)
    assert (period.diff() <= 1e-7).all()  # a faster command never gets a longer period


def test_step_reproduces_the_env_joint_targets(exported):
    runner, controller, _ = exported
    env, t = runner.env, runner.env.torch
    robot = env.constants.num_obs_robot
    dec = env.cpg_decimation
    env.fix_command(None)
    env.reset()
    state = controller.initial_state(t.command.clone())
    alive = torch.ones(N, dtype=torch.bool)  # worlds that have not been reset (their clock restarts)
    # after SWITCH_AT steps, half the worlds go to 1.2 m/s (bound in multigait), half to 0.3 (trot)
    switched = torch.where(torch.arange(N) % 2 == 0, 1.2, 0.3)
    compared = 0
    with torch.inference_mode():
        for k in range(STEPS):
            if k == SWITCH_AT:
                env.fix_command(switched)  # the env takes it at the end of this step (select_gait)
            if k % dec == 0:
                if runner.high is not None:
                    env.step_high(controller.act_high(t.obs_high.clone()))
                else:
                    env.step_high()
            targets, state = controller.step(t.obs[:, :robot].clone(), t.command.clone(), state)
            env.step(controller.act_low(t.obs.clone()))  # the controller's own deterministic action
            done = t.done.bool()
            ok = alive & ~done  # a world reset by this step holds its nominal targets now
            torch.testing.assert_close(
                env.world.torch.targets[ok], targets[ok], rtol=0, atol=ATOL, msg=lambda m: f"step {k}: {m}"
            )
            compared += int(ok.sum())
            alive &= ~done
    assert compared >= STEPS * N * 3 // 4
    # the commands did change, and for multigait the gait with them
    assert torch.equal(t.command, switched)
    if len(runner.spec.gait_names) > 1:
        assert torch.equal(state["gait"][alive], t.gait.long()[alive])
        assert set(t.gait[alive].tolist()) == {0, 2}


def test_controller_needs_no_autograd(exported):
    # Called with grad enabled first (the TorchScript executor profiles those calls), then under
    # inference_mode as a deployment loop would: with parameters that required grad, the optimised
    # graph tried to save inference tensors for backward and raised.
    runner, controller, _ = exported
    assert not any(p.requires_grad for p in controller.parameters())
    t, robot = runner.env.torch, runner.env.constants.num_obs_robot
    obs, command = t.obs.clone(), t.command.clone()
    for _ in range(3):
        controller.step(obs[:, :robot], command, controller.initial_state(command))
        assert not controller.act_low(obs).requires_grad
    with torch.inference_mode():
        state = controller.initial_state(command)
        for _ in range(3):
            targets, state = controller.step(obs[:, :robot], command, state)
            controller.act_low(obs)
    assert torch.isfinite(targets).all()
