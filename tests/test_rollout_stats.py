"""The rollout's logged sums (training/rollout_stats.py) against a float64 recomputation of what the runner
logs: per-step means summed over the steps, ended episodes' returns and lengths, falls, gait shares."""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

from hgait_warp.gait.constants import NUM_TERMS
from hgait_warp.sim.env import GaitEnv
from hgait_warp.training.rollout_stats import RolloutStats
from hgait_warp.training.runner import Runner
from tests.test_train import make_spec


def reference(steps, ep_return, ep_length):
    """The runner's former torch logging, in float64 numpy."""
    acc = dict(reward=0.0, terms=np.zeros(NUM_TERMS), track=0.0, gait=np.zeros(3), ended=0.0)
    acc.update(ended_return=0.0, ended_length=0.0, falls=0.0)
    for s in steps:
        acc["reward"] += s["reward"].mean()
        acc["terms"] += s["terms"].mean(0)
        acc["track"] += np.abs(s["lin_vel"][:, 0] - s["command"]).mean()
        acc["gait"] += np.bincount(s["gait"], minlength=3)
        done = s["done"] != 0
        ep_return += s["reward"]
        ep_length += 1
        acc["ended"] += done.sum()
        acc["ended_return"] += (ep_return * done).sum()
        acc["ended_length"] += (ep_length * done).sum()
        acc["falls"] += (done & (s["timeout"] == 0)).mean()
        ep_return[done] = 0.0
        ep_length[done] = 0.0
    return acc


def test_the_per_world_sums_are_the_runners_logged_numbers():
    rng = np.random.default_rng(3)
    n, steps = 37, 25
    stats = RolloutStats(n, 3, "cpu")
    stats.ep_return.copy_(torch.from_numpy(rng.normal(size=n).astype(np.float32)))
    stats.ep_length.copy_(torch.from_numpy(rng.integers(0, 9, n).astype(np.float32)))
    ep_return, ep_length = stats.ep_return.double().numpy().copy(), stats.ep_length.double().numpy().copy()
    stats.sums.fill_(7.0)  # what an earlier rollout left: start() clears it
    stats.start()
    drawn = []
    for _ in range(steps):
        done = (rng.random(n) < 0.2).astype(np.int32)
        s = dict(
            reward=rng.normal(size=n).astype(np.float32),
            terms=rng.random((n, NUM_TERMS)).astype(np.float32),
            lin_vel=rng.normal(size=(n, 3)).astype(np.float32),
            command=rng.random(n).astype(np.float32) * 1.5,
            gait=rng.integers(0, 3, n).astype(np.int32),
            done=done,
            timeout=(done * (rng.random(n) < 0.5)).astype(np.int32),
        )
        drawn.append(s)
        buf = type("Buf", (), {k: wp.array(v, device="cpu") for k, v in s.items() if k != "lin_vel"})
        stats.add_step(buf, wp.array(s["lin_vel"], device="cpu"))
    want = reference(drawn, ep_return, ep_length)
    got = {k: v.double().numpy() for k, v in stats.totals().items()}
    for key, value in want.items():
        np.testing.assert_allclose(got[key], value, rtol=1e-5, atol=1e-4, err_msg=key)
    np.testing.assert_allclose(stats.ep_return.numpy(), ep_return, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(stats.ep_length.numpy(), ep_length)


def test_a_rollouts_logged_reward_and_episodes_are_those_its_storage_holds():
    spec = make_spec("multigait", train={"num_envs": 8, "rollout_steps": 20}, timing={"episode_length": 0.1})
    runner = Runner(spec, GaitEnv(spec, 8, "cpu"))
    acc = runner.rollout()
    storage = runner.low.storage
    rewards, dones = storage.rewards.double(), storage.dones.double()
    falls = (dones * (1.0 - storage.timeouts.double())).sum() / 8
    assert float(acc["ended"]) == float(dones.sum()) > 0  # 0.1 s episodes: some end in the rollout
    np.testing.assert_allclose(float(acc["reward"]), float(rewards.sum() / 8), rtol=1e-5)
    np.testing.assert_allclose(float(acc["falls"]), float(falls), rtol=1e-6)
    assert float(acc["gait"].sum()) == 8 * 20  # every world-step in one gait
