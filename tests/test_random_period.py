"""train.random_period: a share of the worlds runs on drawn CPG periods instead of the CPG policy's.

Checked against what the runner hands the env: the drawn worlds' periods lie in the range and change
every ``hold``; the other worlds get the policy's own action; the CPG policy's samples from the drawn
worlds are masked out of its update, and only until ``until`` of the budget; the draws follow the seed
and survive a resume bit for bit. The spec's errors name the field."""

from __future__ import annotations

import pytest
import torch
from pydantic import ValidationError

from gaitspec import load_spec
from gaitspec.models import error_summary
from hgait_warp.sim.env import GaitEnv
from hgait_warp.training.checkpoint import load_checkpoint
from hgait_warp.training.runner import Runner
from hgait_warp.training.train import train
from tests.test_train import SPECS, assert_payloads_identical, make_spec

pytestmark = pytest.mark.usefixtures("one_thread")

N, CPG_STEPS = 8, 4  # worlds; CPG windows per rollout (rollout_steps 20, decimation 5)


def drawing_spec(**draw):
    draw = {"fraction": 0.5, "hold": 0.1, "period": (0.2, 0.6), **draw}
    return make_spec("multigait", train={"num_envs": N, "rollout_steps": 20, "iterations": 4, "random_period": draw})


def record(runner: Runner) -> list[dict]:
    """Per iteration: what the env got at each CPG step, what the policy chose, and the CPG samples' mask."""
    log: list[dict] = []
    step_high, update = runner.env.step_high, runner.high.update

    def env_step_high(action=None):
        log[-1]["env"].append(action.clone())
        log[-1]["command"].append(runner.env.torch.command.clone())
        log[-1]["policy"].append(runner.high._pending[1].clone())  # the policy's sampled action, held for storage
        step_high(action)

    def high_update():
        log[-1]["valid"] = runner.high.storage.valid.clone()
        return update()

    runner.env.step_high, runner.high.update = env_step_high, high_update
    for _ in range(runner.spec.train.iterations):
        log.append({"env": [], "policy": [], "command": []})
        runner.step()
    return log


def test_drawn_worlds_get_held_draws_in_range_and_the_policy_learns_from_the_others_only_until_until():
    spec = drawing_spec(until=0.5)  # iterations 1-2 draw, 3-4 do not
    log = record(Runner(spec, GaitEnv(spec, N, "cpu"), cuda_graph=False))
    drawn, own = slice(0, N // 2), slice(N // 2, N)
    for it, entry in enumerate(log):
        env, policy = torch.stack(entry["env"]), torch.stack(entry["policy"])  # [CPG_STEPS, N, 1]
        assert env.shape == (CPG_STEPS, N, 1)
        if it < 2:
            assert torch.equal(env[:, own], policy[:, own])
            periods = env[:, drawn, 0]
            assert ((periods >= 0.2) & (periods <= 0.6)).all()
            # hold 0.1 s = 2 CPG windows: a new draw at windows 0 and 2 of each rollout (4 windows each)
            assert torch.equal(periods[0], periods[1]) and torch.equal(periods[2], periods[3])
            assert not torch.equal(periods[1], periods[2])
            assert not torch.equal(periods[:, 0], periods[:, 1])  # each world its own draw
            assert (entry["valid"][:, drawn] == 0).all() and (entry["valid"][:, own] == 1).all()
        else:
            assert torch.equal(env, policy)
            assert (entry["valid"] == 1).all()


def test_a_fixed_period_runs_every_world_on_it_and_the_cpg_policy_learns_nothing():
    # Runner(fixed_period=T): the low level alone under T (tools/compare_rsl_rl.py --period)
    spec = make_spec("multigait", train={"num_envs": N, "rollout_steps": 20, "iterations": 2})
    runner = Runner(spec, GaitEnv(spec, N, "cpu"), cuda_graph=False, fixed_period=0.4)
    before = [p.detach().clone() for p in runner.high.actor_critic.parameters()]
    for entry in record(runner):
        assert torch.equal(torch.stack(entry["env"]), torch.full((CPG_STEPS, N, 1), 0.4))
        assert (entry["valid"] == 0).all()
    assert all(torch.equal(a, b) for a, b in zip(before, runner.high.actor_critic.parameters()))
    torch.testing.assert_close(runner.env.torch.obs[:, 26], torch.full((N,), 0.4))  # the low level sees T
    with pytest.raises(ValueError, match="end_to_end"):
        base = make_spec("baseline", train={"num_envs": 2})
        Runner(base, GaitEnv(base, 2, "cpu"), cuda_graph=False, fixed_period=0.4)


@pytest.mark.parametrize("jitter", [0.0, 0.2])
def test_drawn_by_command_the_period_falls_linearly_with_the_command(jitter):
    # draw: command, by hand: T = hi - (hi - lo) (v - v_lo) / (v_hi - v_lo), within +- jitter / 2 of the range
    spec = drawing_spec(draw="command", jitter=jitter, period=(0.2, 0.8))
    for entry in record(Runner(spec, GaitEnv(spec, N, "cpu"), cuda_graph=False)):
        periods = torch.stack(entry["env"])[:, : N // 2, 0].double()
        v = torch.stack(entry["command"])[:, : N // 2].double()
        by_hand = 0.8 - 0.6 * (v - 0.1) / 1.4
        assert (periods - by_hand).abs().max() <= 0.3 * jitter + 1e-6
        assert ((periods >= 0.2 - 1e-6) & (periods <= 0.8 + 1e-6)).all()
        if jitter == 0:
            torch.testing.assert_close(periods, by_hand, atol=1e-6, rtol=0)
        else:
            assert (periods - by_hand).abs().max() > 0.01  # the jitter moves it


def test_the_draws_follow_the_seed():
    def draws(seed):
        spec = drawing_spec().model_copy(update={"seed": seed})
        spec = spec.model_copy(update={"train": spec.train.model_copy(update={"iterations": 1})})
        # the drawn worlds only: the others take the policy's action, whose initial weights come from torch's
        # global generator (train() seeds it)
        return torch.stack(record(Runner(spec, GaitEnv(spec, N, "cpu"), cuda_graph=False))[0]["env"])[:, : N // 2]

    a, b, c = draws(1), draws(1), draws(2)
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_a_resumed_run_draws_what_the_uninterrupted_run_draws(tmp_path):
    spec = make_spec(
        "multigait",
        train={
            "num_envs": 4,
            "rollout_steps": 10,
            "iterations": 4,
            "checkpoint_every": 100,
            "random_period": {"fraction": 0.5, "hold": 0.15},
        },
        curriculum={"schedule": "iteration"},  # the half run's smaller budget would re-plan the budget schedule
    )
    quiet = dict(device="cpu", tensorboard=False, export=False)
    train(spec, tmp_path / "full", **quiet)
    half = spec.model_copy(update={"train": spec.train.model_copy(update={"iterations": 2})})
    train(half, tmp_path / "split", **quiet)
    train(spec, tmp_path / "split", resume=True, **quiet)
    a = load_checkpoint(tmp_path / "full" / "checkpoints" / "latest.pt")
    b = load_checkpoint(tmp_path / "split" / "checkpoints" / "latest.pt")
    assert a["random_period"]["windows"] == 4 * 2  # two CPG windows per rollout, four rollouts
    assert_payloads_identical(a, b)


def test_off_by_default_and_out_of_the_hash():
    spec = load_spec(SPECS / "multigait-robust.yaml")  # no period draws in it
    assert spec.train.random_period.fraction == 0.0
    assert "random_period" not in spec.model_dump(mode="json", exclude=spec._unset_since_v1())["train"]
    assert (
        Runner(
            spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": 2})}), GaitEnv(spec, 2, "cpu")
        ).random_period
        is None
    )
    on = drawing_spec()
    assert on.hash() != drawing_spec(fraction=0.0).hash()


@pytest.mark.parametrize(
    "name, draw, needle",
    [
        ("baseline", {"fraction": 0.5}, "train.random_period: an end_to_end controller has no CPG period to draw"),
        (
            "multigait",
            {"fraction": 0.5, "period": (0.05, 0.5)},
            "train.random_period.period [0.05, 0.5] must lie within cpg.period [0.1, 1.2]",
        ),
        (
            "multigait",
            {"fraction": 1.0},
            "train.random_period: fraction 1 until the end leaves the CPG policy no sample",
        ),
        ("multigait", {"fraction": 1.5}, "train.random_period.fraction: Input should be less than or equal to 1"),
        ("multigait", {"hold": 0}, "train.random_period.hold"),
    ],
)
def test_bad_settings_are_spec_errors_naming_the_field(name, draw, needle):
    with pytest.raises(ValidationError) as info:
        make_spec(name, train={"num_envs": N, "random_period": draw})
    assert needle in error_summary(info.value), error_summary(info.value)
