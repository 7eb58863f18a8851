"""policy.*.initial_min_std: a learned std's floor that moves over the training budget.

Checked against hand-computed schedules and an independent float64 std: the floor is initial_min_std at the
first iteration and min_std from min_std_until of the budget on, linear in between; the std is floor +
softplus(raw) ('softplus') or max(raw, floor) ('scalar') at every floor; the runner sets the floor of each
iteration before its rollout, for the CPG policy and the low level alike. The spec's errors name the field."""

from __future__ import annotations

import math

import pytest
import torch
from pydantic import ValidationError

from gaitspec.learning import PolicyNet
from gaitspec.models import error_summary
from hgait_warp.ppo.modules import ActorCritic
from hgait_warp.sim.env import GaitEnv
from hgait_warp.training.runner import Runner
from tests.test_train import make_spec

pytestmark = pytest.mark.usefixtures("one_thread")


def test_the_floor_moves_linearly_from_initial_min_std_to_min_std_by_min_std_until():
    net = PolicyNet(hidden=[8], init_std=0.2, min_std=0.02, initial_min_std=0.1, min_std_until=0.5)
    # budget 100: the floor reaches 0.02 at iteration 50 and stays; 0.1 - 0.08 * i / 50 before
    for i, floor in [(0, 0.1), (10, 0.084), (25, 0.06), (49, 0.0216), (50, 0.02), (99, 0.02)]:
        assert net.min_std_at(i, 100) == pytest.approx(floor, abs=1e-12)
    rising = PolicyNet(hidden=[8], init_std=0.5, min_std=0.3, initial_min_std=0.1)  # over the whole budget
    assert rising.min_std_at(0, 10) == pytest.approx(0.1) and rising.min_std_at(5, 10) == pytest.approx(0.2)
    assert PolicyNet(hidden=[8], min_std=0.2).min_std_at(7, 10) == 0.2  # no schedule: min_std throughout


def fixed_floor_policy() -> dict:
    """multigait's policy with the CPG policy's floor fixed (the spec's own schedule left out)."""
    base = make_spec("multigait").policy.model_dump()
    base["high"].update(initial_min_std=None, min_std=0.1, min_std_from=0.0, min_std_until=1.0)
    return base


def test_the_floor_holds_until_min_std_from_then_moves():
    net = PolicyNet(hidden=[8], init_std=0.2, min_std=0.02, initial_min_std=0.1, min_std_from=0.5, min_std_until=0.8)
    # budget 100: 0.1 to iteration 50, then 0.1 - 0.08 * (i - 50) / 30, 0.02 from iteration 80
    for i, floor in [(0, 0.1), (50, 0.1), (65, 0.06), (77, 0.028), (80, 0.02), (99, 0.02)]:
        assert net.min_std_at(i, 100) == pytest.approx(floor, abs=1e-12)


@pytest.mark.parametrize(
    ("high", "message"),
    [
        ({"learn_std": False, "initial_min_std": 0.05}, "policy.high: initial_min_std: a fixed std"),
        ({"init_std": 0.2, "initial_min_std": 0.3}, "policy.high: initial_min_std 0.3 exceeds init_std 0.2"),
        ({"min_std_until": 0.0}, "policy.high.min_std_until: Input should be greater than 0"),
        ({"initial_min_std": -0.1}, "policy.high.initial_min_std: Input should be greater than or equal to 0"),
        (
            {"initial_min_std": 0.1, "min_std_from": 0.7, "min_std_until": 0.5},
            "policy.high: min_std_from 0.7 must come before min_std_until 0.5",
        ),
        ({"min_std_from": 0.5}, "policy.high: min_std_from and min_std_until schedule a floor that moves"),
    ],
)
def test_a_bad_floor_schedule_is_a_spec_error_naming_the_field(high, message):
    base = fixed_floor_policy()
    with pytest.raises(ValidationError) as exc:
        make_spec("multigait", policy={**base, "high": {**base["high"], **high}})
    assert message in error_summary(exc.value)


def test_the_amplitudes_own_std_may_not_start_below_a_moving_floor():
    base = fixed_floor_policy()  # cpg.amplitude_std 0.25
    with pytest.raises(ValidationError) as exc:
        make_spec("multigait", policy={**base, "low": {**base["low"], "initial_min_std": 0.3}})
    assert "cpg.amplitude_std (0.25) lies below policy.low.initial_min_std (0.3)" in error_summary(exc.value)


@pytest.mark.parametrize("std_type", ["softplus", "scalar"])
def test_the_std_follows_the_moved_floor_as_its_float64_formula(std_type):
    ac = ActorCritic(3, 2, [8], [8], init_std=[0.3, 0.12], min_std=0.1, std_type=std_type)
    with torch.no_grad():
        ac.std_param.copy_(torch.tensor([0.25, -1.5]) if std_type == "softplus" else torch.tensor([0.25, 0.04]))
    raw = ac.std_param.detach().double()
    for floor in (0.1, 0.05, 0.0):
        ac.set_min_std(floor)
        if std_type == "softplus":
            expected = [floor + math.log1p(math.exp(r)) for r in raw.tolist()]
        else:
            expected = [max(r, floor, 1e-6) for r in raw.tolist()]
        assert ac.std.double().tolist() == pytest.approx(expected, rel=1e-6)
        _, log_prob, _, _, std = ac.act(torch.zeros(1, 3), noise=torch.zeros(1, 2))
        assert log_prob.item() == pytest.approx(
            -sum(math.log(s) + 0.5 * math.log(2 * math.pi) for s in expected), abs=1e-6
        )


def test_the_runner_sets_each_iterations_floor_before_its_rollout():
    base = fixed_floor_policy()
    high = {**base["high"], "init_std": 0.2, "min_std": 0.02, "initial_min_std": 0.1, "min_std_until": 0.5}
    low = {**base["low"], "init_std": 1.0, "min_std": 0.2, "initial_min_std": 0.25}
    spec = make_spec(
        "multigait",
        train={"num_envs": 4, "rollout_steps": 10, "iterations": 4},
        policy={**base, "high": high, "low": low},
    )
    runner = Runner(spec, GaitEnv(spec, 4, "cpu"), cuda_graph=False)
    seen: list[tuple[float, float, float, float]] = []
    rollout = runner.rollout

    def recording_rollout():
        high_ac, low_ac = runner.high.actor_critic, runner.low.actor_critic
        seen.append(
            (high_ac.std_floor.item(), high_ac.std.min().item(), low_ac.std_floor.item(), low_ac.std.min().item())
        )
        return rollout()

    runner.rollout = recording_rollout
    for _ in range(4):
        runner.step()
    # high: 0.1 -> 0.02 by iteration 2 of 4; low: 0.25 -> 0.2 over the 4
    for (high_floor, high_std, low_floor, low_std), want_high, want_low in zip(
        seen, [0.1, 0.06, 0.02, 0.02], [0.25, 0.2375, 0.225, 0.2125], strict=True
    ):
        assert high_floor == pytest.approx(want_high) and low_floor == pytest.approx(want_low)
        assert high_std >= high_floor and low_std >= low_floor
