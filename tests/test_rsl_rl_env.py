"""rsl_rl interop: GaitVecEnv is an rsl_rl VecEnv over GaitEnv that OnPolicyRunner trains (the baseline end
to end, a hierarchical spec's low level under a fixed or scripted CPG period), with hgait's curriculum."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

pytest.importorskip("rsl_rl")

from gaitspec.io import load_spec
from hgait_warp.training.rsl_rl_env import GaitVecEnv, attach_curriculum, rsl_rl_train_cfg

SPECS = Path(__file__).resolve().parents[1] / "specs"
pytestmark = pytest.mark.slow


def small(name: str, **timing):
    spec = load_spec(SPECS / f"{name}.yaml")
    update = {"train": spec.train.model_copy(update={"num_envs": 4, "rollout_steps": 10})}
    if timing:
        update["timing"] = spec.timing.model_copy(update=timing)
    return spec.model_copy(update=update)


def test_on_policy_runner_trains_the_baseline_two_iterations_with_the_curriculum():
    from rsl_rl.runners import OnPolicyRunner

    spec = small("baseline")
    torch.manual_seed(0)
    env = GaitVecEnv(spec, device="cpu")
    runner = OnPolicyRunner(env, rsl_rl_train_cfg(spec), log_dir=None, device="cpu")
    attach_curriculum(runner, env)
    before = [p.detach().clone() for p in runner.alg.actor.parameters()]
    runner.learn(2)
    assert runner.current_learning_iteration == 1
    assert any(not torch.equal(a, b) for a, b in zip(before, runner.alg.actor.parameters()))
    k = spec.curriculum
    assert env.cost_scale == pytest.approx(k.k_c0 ** (k.k_d**2))  # the paper's schedule: k_c <- k_c^k_d
    assert float(env.env.torch.cost_scale) == pytest.approx(env.cost_scale)
    assert runner.alg.actor.distribution.std_param.numel() == env.num_actions


def test_handed_out_observations_are_never_overwritten():
    env = GaitVecEnv(small("baseline"), device="cpu")
    obs = env.get_observations()
    kept = obs["policy"].clone()
    assert obs["policy"].data_ptr() != env.env.torch.obs.data_ptr()
    gen = torch.Generator().manual_seed(0)
    for _ in range(3):
        nxt, reward, done, extras = env.step(torch.randn(env.num_envs, env.num_actions, generator=gen) * 0.3)
        assert torch.equal(obs["policy"], kept)  # the previous step's observation is untouched
        assert nxt["policy"].data_ptr() != env.env.torch.obs.data_ptr()
        obs, kept = nxt, nxt["policy"].clone()
        assert reward.shape == done.shape == extras["time_outs"].shape == (env.num_envs,)
        assert reward.data_ptr() != env.env.torch.reward.data_ptr()


def test_time_outs_are_episode_ends_that_are_not_failures():
    env = GaitVecEnv(small("baseline", episode_length=0.1), device="cpu")  # 10 low-level steps
    assert env.max_episode_length == 10
    for step in range(10):
        _, _, done, extras = env.step(torch.zeros(env.num_envs, env.num_actions))
    timeouts = extras["time_outs"]
    assert timeouts.dtype == torch.bool and bool(timeouts.any())
    assert bool((done[timeouts] == 1).all())  # every timeout is a done
    env.episode_length_buf = torch.full((env.num_envs,), 3)  # OnPolicyRunner's init_at_random_ep_len
    assert env.episode_length_buf.tolist() == [3] * env.num_envs


def test_the_low_level_under_a_fixed_or_scripted_cpg_period():
    spec = small("multigait")
    fixed = GaitVecEnv(spec, device="cpu", period=0.4)
    for _ in range(6):  # across a CPG step (decimation 5): the period is given again
        fixed.step(torch.zeros(fixed.num_envs, fixed.num_actions))
    torch.testing.assert_close(2 * math.pi / fixed.env.torch.freq, torch.full((4,), 0.4))

    def by_command(command):  # faster commands, shorter periods
        return 0.9 - 0.4 * command

    scripted = GaitVecEnv(spec, device="cpu", period=by_command)
    scripted.step(torch.zeros(scripted.num_envs, scripted.num_actions))
    t = scripted.env.torch
    torch.testing.assert_close(2 * math.pi / t.freq, by_command(t.command).clamp(*spec.cpg.period))
    assert scripted.get_observations()["policy"].shape == (4, scripted.env.num_obs)


def test_misuse_is_named():
    with pytest.raises(ValueError, match="period"):
        GaitVecEnv(small("multigait"), device="cpu")
    with pytest.raises(ValueError, match="end_to_end"):
        GaitVecEnv(small("baseline"), device="cpu", period=0.5)
    with pytest.raises(ValueError, match="outside"):
        GaitVecEnv(small("multigait"), device="cpu", period=3.0)


def test_train_cfg_carries_the_specs_ppo_settings():
    spec = load_spec(SPECS / "baseline.yaml")
    cfg = rsl_rl_train_cfg(spec)
    alg, p = cfg["algorithm"], spec.ppo
    assert (alg["learning_rate"], alg["schedule"], alg["desired_kl"]) == (p.learning_rate, "adaptive", p.desired_kl)
    assert (alg["num_learning_epochs"], alg["num_mini_batches"], alg["gamma"], alg["lam"]) == (4, 4, 0.996, 0.95)
    assert (alg["clip_param"], alg["value_loss_coef"], alg["entropy_coef"], alg["max_grad_norm"]) == (0.2, 0.5, 0, 0.5)
    assert cfg["actor"]["distribution_cfg"]["std_range"][0] == spec.policy.low.min_std
    assert cfg["actor"]["hidden_dims"] == [128, 128] and cfg["actor"]["activation"] == "lrelu"
    assert cfg["num_steps_per_env"] == spec.train.rollout_steps


def test_train_cfg_refuses_what_rsl_rls_distribution_cannot_hold():
    spec = load_spec(SPECS / "baseline.yaml")
    low = spec.policy.low.model_copy(update={"initial_min_std": 0.5})
    with pytest.raises(ValueError, match="policy.low.initial_min_std: rsl_rl's GaussianDistribution has a fixed"):
        rsl_rl_train_cfg(spec.model_copy(update={"policy": spec.policy.model_copy(update={"low": low})}))
    with pytest.raises(ValueError, match="cpg.amplitude_std: rsl_rl's GaussianDistribution takes one init_std"):
        rsl_rl_train_cfg(load_spec(SPECS / "multigait.yaml"))


def test_a_diverged_world_is_a_termination_with_reward_zero_and_is_counted():
    env = GaitVecEnv(small("baseline"), device="cpu")
    actions = torch.zeros(env.num_envs, env.num_actions)
    env.step(actions)
    env.env.world.torch.qpos[1, 2] = float("nan")  # world 1's trunk height
    obs, reward, done, extras = env.step(actions)
    assert done.tolist() == [0, 1, 0, 0] and not bool(extras["time_outs"][1])
    assert reward[1] == 0 and torch.isfinite(obs["policy"]).all()  # reset: rsl_rl's NaN check passes
    assert float(extras["log"]["/hgait/diverged_worlds"]) == 1.0
    _, _, _, extras = env.step(actions)
    assert float(extras["log"]["/hgait/diverged_worlds"]) == 0.0  # counted once
    env.advance_curriculum()
    assert env.diverged_total == 1


def test_the_readme_example_trains(monkeypatch):
    # The README's rsl_rl block as written, at a CPU size: 4 envs, 2 iterations, no log folder.
    import re

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", readme, flags=re.S) if "OnPolicyRunner" in b]
    cpu_size = {
        "num_envs=4096": "num_envs=4",
        '"cuda:0"': '"cpu"',
        'log_dir="runs/rsl-baseline"': "log_dir=None",
        "runner.learn(spec.train.iterations)": "runner.learn(2)",
    }
    for old, new in cpu_size.items():
        assert old in block, old  # the README still says this
        block = block.replace(old, new)
    monkeypatch.chdir(root)  # its spec path is relative to the repository
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    assert scope["runner"].current_learning_iteration == 1 and scope["env"].iterations == 2


def test_the_budget_schedule_reaches_k_c_final_at_the_specs_last_iteration():
    spec = small("baseline")
    spec = spec.model_copy(
        update={
            "curriculum": spec.curriculum.model_copy(update={"schedule": "budget"}),
            "train": spec.train.model_copy(update={"iterations": 3}),
        }
    )
    env = GaitVecEnv(spec, device="cpu")
    for _ in range(3):
        env.advance_curriculum()
    assert env.cost_scale == pytest.approx(spec.curriculum.k_c_final)
