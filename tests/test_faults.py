"""Numerical and buffer faults: a NaN world, parameter or loss, a diverging world over njmax, contact buffers
too small; each is flagged, contained and counted, and training goes on or stops naming the size to set.

Each test names, in a comment, the protection it checks: without it the test fails.
"""

from __future__ import annotations

import copy
import json
import math

import pytest
import torch

from hgait_warp.sim.env import GaitEnv
from hgait_warp.training.runner import Runner
from tests.tiny_runs import make_spec, tiny, tiny_train, write_spec


@pytest.fixture(scope="module")
def runner():
    # no period draws: a drawn world's CPG samples are masked too, and these tests count the fault's mask alone
    spec = make_spec("multigait", train={"num_envs": 4, "rollout_steps": 10, "random_period": {"fraction": 0.0}})
    r = Runner(spec, GaitEnv(spec, 4, "cpu"))
    r.step()  # a clean first iteration
    return r


def capture_storage(monkeypatch, learner) -> dict:
    kept: dict = {}
    update = learner.update

    def wrapped():
        s = learner.storage
        kept.update({k: getattr(s, k).clone() for k in ("valid", "rewards", "obs", "actions")})
        return update()

    monkeypatch.setattr(learner, "update", wrapped)
    return kept


def test_a_nan_world_is_counted_reset_and_kept_out_of_the_batch(runner, monkeypatch):
    # Protection: the env flags the world (sim.py robot_state), counts it and marks its sample invalid
    # (episode.py advance_episode), resets it; the runner keeps the high-level sample of that CPG window
    # out too (a window is invalid if any of its sub-steps is). Without the reset the world stays NaN
    # and is counted every step; without the mask its sample enters the batch with valid = 1.
    env = runner.env
    world, at = 1, 3  # world 1's trunk height becomes NaN before the 4th low-level step
    step, calls = env.step, [0]

    def poisoned(action=None):
        if calls[0] == at:
            env.world.torch.qpos[world, 2] = float("nan")
        calls[0] += 1
        step(action)

    monkeypatch.setattr(env, "step", poisoned)
    low, high = capture_storage(monkeypatch, runner.low), capture_storage(monkeypatch, runner.high)
    stats = runner.step()
    assert stats.diverged == 1 and stats.scalars()["train/diverged_worlds"] == 1.0
    expected = torch.ones_like(low["valid"])
    expected[at, world] = 0
    assert torch.equal(low["valid"], expected)
    assert low["rewards"][at, world] == 0 and torch.isfinite(low["rewards"]).all()
    assert stats.low["nonfinite_samples"] == 0  # the env marked it: the storage's fallback never had to
    window = at // env.cpg_decimation
    expected_high = torch.ones_like(high["valid"])
    expected_high[window, world] = 0
    assert torch.equal(high["valid"], expected_high)
    # the world was reset (its clock restarted at the fault) and is finite again; nothing else was
    assert torch.isfinite(env.world.torch.qpos).all()
    assert env.torch.step[world] == runner.spec.train.rollout_steps - at - 1
    for learner in (runner.low, runner.high):
        assert all(torch.isfinite(p).all() for p in learner.actor_critic.parameters())
    monkeypatch.undo()
    again = runner.step()  # training goes on
    assert again.diverged == 0 and math.isfinite(again.reward)


def test_a_nan_parameter_undoes_the_update_and_is_reported(runner, monkeypatch):
    # Protection: PPO.update's final check restores the last good model and Adam state and reports
    # nan_restored. Without it the NaN std reaches the next rollout (NaN actions, or the "std >= 0"
    # crash of torch.distributions).
    learner = runner.low
    good_model = copy.deepcopy(learner.actor_critic.state_dict())
    good_opt = copy.deepcopy(learner.optimizer.state_dict())
    real_step, count = learner.optimizer.step, [0]

    def poisoned_step(*args, **kwargs):
        out = real_step(*args, **kwargs)
        if not learner.optimizer.found_inf:  # a step taken (fused Adam skips where found_inf is set)
            count[0] += 1
        if count[0] == 3:
            with torch.no_grad():
                learner.actor_critic.std_param.fill_(float("nan"))
        return out

    monkeypatch.setattr(learner.optimizer, "step", poisoned_step)
    restores = learner.nan_restores
    stats = runner.step()
    assert count[0] == 3  # the steps after the NaN are skipped: their loss is NaN
    assert stats.low["nan_restored"] == 1.0 and learner.nan_restores == restores + 1
    assert stats.high["nan_restored"] == 0.0  # the other learner is not touched
    for k, v in learner.actor_critic.state_dict().items():
        assert torch.equal(v, good_model[k]), k
    for k, v in learner.optimizer.state_dict()["state"].items():
        for name, x in v.items():
            assert torch.equal(x, good_opt["state"][k][name]), (k, name)
    monkeypatch.undo()
    stats = runner.step()  # the next iteration samples with the restored std and updates normally
    assert stats.low["nan_restored"] == 0.0 and math.isfinite(stats.reward)
    assert not torch.equal(learner.actor_critic.state_dict()["std_param"], good_model["std_param"])


def test_a_nan_loss_skips_the_step_and_is_reported(runner, monkeypatch):
    # Protection: PPO.update skips the optimiser step of a non-finite loss (and reports it). Without
    # it the NaN gradient reaches the parameters (and the whole update is then undone).
    learner = runner.high
    evaluate, calls = learner.actor_critic.evaluate, [0]

    def nan_value_once(obs, actions):
        out = list(evaluate(obs, actions))
        calls[0] += 1
        if calls[0] == 2:
            out[2] = out[2] * float("nan")  # the critic's value: the loss becomes NaN
        return tuple(out)

    monkeypatch.setattr(learner.actor_critic, "evaluate", nan_value_once)
    skipped = learner.skipped_steps
    before = copy.deepcopy(learner.actor_critic.state_dict())
    stats = runner.step()
    assert stats.high["skipped_steps"] == 1 and learner.skipped_steps == skipped + 1
    assert stats.high["nan_restored"] == 0.0
    after = learner.actor_critic.state_dict()
    assert all(torch.isfinite(v).all() for v in after.values())
    assert any(not torch.equal(after[k], before[k]) for k in after)  # the other steps were taken


def test_a_contact_buffer_overflow_names_the_size_to_set(cli, monkeypatch, tmp_path):
    # Protection: the runner's check_overflow (on the first iteration, then every 10, and at the end
    # of a run). Without it a run with dropped contacts finishes silently with exit code 0.
    import hgait_warp.sim.world as sim

    sizes = sim.default_sizes
    monkeypatch.setattr(sim, "default_sizes", lambda mjm: (1, sizes(mjm)[1]))  # one contact per world
    result = cli(
        *tiny_train(write_spec(tmp_path), tmp_path / "run", iterations=2),
    )
    assert "Traceback" not in result.output
    assert result.exit_code == 1, result.output
    assert "contact buffer overflow" in result.output and "nconmax=" in result.output.replace("\n", "")


@pytest.mark.slow
def test_a_world_over_njmax_is_flagged_diverged_alone_and_training_goes_on():
    # Protection: record_overflow flags a world whose constraint rows overflowed as diverged (so the env
    # resets and counts it) and check_overflow stops only where njmax cannot hold the robot standing.
    # Before: nothing was flagged and check_overflow raised for any overflow.
    import math

    from hgait_warp.sim.sizing import standing_rows
    from hgait_warp.sim.world import LaikagoWorld

    spec = make_spec("trot")
    world = LaikagoWorld(spec, 2, njmax=16)
    assert standing_rows(world.mjm) == 16
    world.torch.qpos[0, 3:7] = torch.tensor([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])  # tipped over
    flagged = []
    for _ in range(40):
        world.simulate()
        world.update_state()
        flagged.append(tuple(world.torch.diverged.tolist()))
    stats = world.overflow_stats()
    assert stats["max_nefc"] > 16 and stats["worlds_over_njmax"] >= 1
    assert (1, 0) in flagged and all(w1 == 0 for _, w1 in flagged)  # the fallen world, never the standing one
    world.check_overflow()  # handled as divergence: does not raise


@pytest.mark.slow
def test_a_contact_pool_overflow_resets_every_world_instead_of_stopping():
    import math

    from hgait_warp.sim.world import LaikagoWorld

    world = LaikagoWorld(make_spec("trot"), 2, nconmax=4)  # room for both robots standing, not one lying
    world.torch.qpos[0, 3:7] = torch.tensor([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])
    flagged = []
    for _ in range(40):
        world.simulate()
        world.update_state()
        flagged.append(tuple(world.torch.diverged.tolist()))
    assert world.overflow_stats()["contact_pool_overflows"] >= 1
    assert (1, 1) in flagged
    world.check_overflow()


@pytest.mark.slow
def test_training_with_diverging_worlds_resets_and_counts_them(cli, tmp_path):
    # The case: PD gains and torque limits that blow every world up. Before: training stopped with
    # a constraint-buffer overflow ("construct LaikagoWorld(..., njmax=144)").
    spec_file = write_spec(tmp_path, tiny("trot"))
    run = tmp_path / "run"
    result = cli(
        *tiny_train(spec_file, run, iterations=2),
        "--set",
        "robot.kp=1e5",
        *[f"--set=robot.torque_limit.{j}=1e5" for j in ("hip", "thigh", "calf")],
    )
    assert result.exit_code == 0, result.output
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(r["train/diverged_worlds"] > 0 for r in rows)


@pytest.mark.slow
def test_njmax_and_nconmax_are_spec_fields_the_world_uses():
    from hgait_warp.sim.world import LaikagoWorld

    spec = make_spec("trot", sim={"njmax": 64, "nconmax": 8})
    assert spec.hash() != make_spec("trot").hash()  # a non-default size is part of the experiment's record
    world = LaikagoWorld(spec, 2)
    assert (world.njmax, world.nconmax, world.naconmax) == (64, 8, 16)
