"""PPO: GAE and the loss against float64 NumPy references, the std, the normaliser, the storage, the NaN
guard, checkpoint/resume, multi-process statistics, and a short learning run (all on the CPU, fast)."""

from __future__ import annotations

import math
import os
import shutil

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from gaitspec.learning import PolicyNet, Ppo
from hgait_warp.cuda_graph import GraphCaptureError, Graphed, collector_held
from hgait_warp.ppo import (
    PPO,
    ActorCritic,
    EmpiricalNormalization,
    RolloutStorage,
    adaptive_lr,
    bounds_loss,
    gae,
    gaussian_kl,
    ppo_loss,
)
from hgait_warp.ppo.modules import STD_FLOOR, gaussian_log_prob

pytestmark = pytest.mark.usefixtures("one_thread")


# --------------------------------------------------------------------------- references (NumPy, float64, loops)
def gae_reference(rewards, values, dones, timeouts, last_values, gamma, lam):
    T, N = rewards.shape
    adv = np.zeros((T, N))
    for e in range(N):
        running = 0.0
        for t in range(T - 1, -1, -1):
            reward = rewards[t, e]
            if timeouts[t, e]:
                reward += gamma * values[t, e]  # bootstrap the truncated episode with V(s_t)
            ended = dones[t, e] or timeouts[t, e]
            next_value = last_values[e] if t == T - 1 else values[t + 1, e]
            if ended:
                delta = reward - values[t, e]
                running = delta
            else:
                delta = reward + gamma * next_value - values[t, e]
                running = delta + gamma * lam * running
            adv[t, e] = running
    return adv, adv + values


def ppo_loss_reference(logp, old_logp, adv, v, v_old, ret, ent, clip, vc, ec, clipped, w):
    keep = [i for i in range(len(w)) if w[i] > 0]
    n = len(keep)
    mean = sum(adv[i] for i in keep) / n
    std = math.sqrt(sum((adv[i] - mean) ** 2 for i in keep) / (n - 1))
    surr, val, entr = 0.0, 0.0, 0.0
    for i in keep:
        a = (adv[i] - mean) / (std + 1e-8)
        r = math.exp(logp[i] - old_logp[i])
        r_clipped = min(max(r, 1 - clip), 1 + clip)
        surr += -min(r * a, r_clipped * a)
        if clipped:
            vc_i = v_old[i] + min(max(v[i] - v_old[i], -clip), clip)
            val += max((v[i] - ret[i]) ** 2, (vc_i - ret[i]) ** 2)
        else:
            val += (v[i] - ret[i]) ** 2
        entr += ent[i]
    surr, val, entr = surr / n, val / n, entr / n
    return surr + vc * val - ec * entr, surr, val, entr


# --------------------------------------------------------------------------- GAE
def test_gae_matches_numpy_reference():
    rng = np.random.default_rng(0)
    T, N, gamma, lam = 9, 6, 0.97, 0.9
    rewards, values, last = rng.normal(size=(T, N)), rng.normal(size=(T, N)), rng.normal(size=N)
    dones = rng.random((T, N)) < 0.2
    timeouts = dones & (rng.random((T, N)) < 0.5)  # timeouts are a subset of dones (rsl_rl's convention)
    timeouts[3, 0] = True  # ... and a timeout alone also ends the episode
    ref_adv, ref_ret = gae_reference(rewards, values, dones, timeouts, last, gamma, lam)
    t = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    adv, ret = gae(t(rewards), t(values), t(dones), t(timeouts), t(last), gamma, lam)
    np.testing.assert_allclose(adv.numpy(), ref_adv, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ret.numpy(), ref_ret, rtol=1e-12, atol=1e-12)


def test_gae_hand_computed():
    # gamma = lam = 0.5, rewards [1, 2, 3], values [1, 1, 1], last value 2.
    # env 0: step 1 times out.  t=2: delta = 3 + 0.5*2 - 1 = 3, A2 = 3
    #   t=1: r' = 2 + 0.5*1 (bootstrap) = 2.5, episode ends: A1 = 2.5 - 1 = 1.5
    #   t=0: delta = 1 + 0.5*1 - 1 = 0.5, A0 = 0.5 + 0.25*1.5 = 0.875.   R = A + V = [1.875, 2.5, 4]
    # env 1: step 1 fails (done, no timeout): A2 = 3, A1 = 2 - 1 = 1, A0 = 0.5 + 0.25*1 = 0.75.  R = [1.75, 2, 4]
    rewards = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    values = torch.ones(3, 2)
    dones = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    timeouts = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    adv, ret = gae(rewards, values, dones, timeouts, torch.tensor([2.0, 2.0]), 0.5, 0.5)
    torch.testing.assert_close(adv, torch.tensor([[0.875, 0.75], [1.5, 1.0], [3.0, 3.0]]))
    torch.testing.assert_close(ret, torch.tensor([[1.875, 1.75], [2.5, 2.0], [4.0, 4.0]]))


def _fill(storage: RolloutStorage, rewards, values, dones, valid, obs=None):
    T, N = rewards.shape
    for t in range(T):
        storage.add(
            obs[t] if obs is not None else torch.zeros(N, storage.obs_dim),
            torch.zeros(N, storage.action_dim),
            torch.zeros(N),
            values[t],
            torch.zeros(N, storage.action_dim),
            torch.ones(N, storage.action_dim),
            rewards[t],
            dones[t],
            None,
            valid[t],
        )


def test_invalid_step_truncates_the_trajectory():
    # One env, values 1, rewards 1, gamma = lam = 0.5, step 1 invalid (reward NaN, as a diverged world's).
    # Step 1: advantage 0, return V = 1. Step 0 bootstraps from V(s_1): A0 = 1 + 0.5*1 - 1 = 0.5.
    # Step 2 is a normal last step: A2 = 1 + 0.5*2 - 1 = 1.
    s = RolloutStorage(1, 3, 2, 1, "cpu")
    rewards = torch.tensor([[1.0], [float("nan")], [1.0]])
    _fill(s, rewards, torch.ones(3, 1), torch.zeros(3, 1), torch.tensor([[1], [0], [1]], dtype=torch.int32))
    s.compute_returns(torch.tensor([2.0]), 0.5, 0.5)
    torch.testing.assert_close(s.advantages[:, 0], torch.tensor([0.5, 0.0, 1.0]))
    torch.testing.assert_close(s.valid[:, 0], torch.tensor([1.0, 0.0, 1.0]))
    assert int(s.nonfinite) == 0  # the env had marked it: not counted as an unexpected non-finite sample
    # the same NaN without the env's mark: invalidated, counted, and the same numbers
    s.clear()
    _fill(s, rewards, torch.ones(3, 1), torch.zeros(3, 1), torch.ones(3, 1))
    s.compute_returns(torch.tensor([2.0]), 0.5, 0.5)
    torch.testing.assert_close(s.advantages[:, 0], torch.tensor([0.5, 0.0, 1.0]))
    assert int(s.nonfinite) == 1 and torch.isfinite(s.rewards).all()


# --------------------------------------------------------------------------- loss
@pytest.mark.parametrize("clipped", [True, False])
def test_ppo_loss_matches_numpy_reference(clipped):
    g = torch.Generator().manual_seed(1)
    B = 64
    r = lambda s=1.0: torch.randn(B, generator=g, dtype=torch.float64) * s  # noqa: E731
    old_logp = r()
    logp = old_logp + r(0.3)  # ratios both inside and outside [0.8, 1.2]
    adv, v_old, ret, ent = r(2.0) + 0.5, r(), r(), r().abs()
    v = v_old + r(0.4)
    w = (torch.rand(B, generator=g) > 0.25).double()
    kw = dict(clip=0.2, value_coef=0.5, entropy_coef=0.01, clipped_value_loss=clipped)
    out = ppo_loss(logp, old_logp, adv, v, v_old, ret, ent, weights=w, **kw)
    ref = ppo_loss_reference(
        *(x.tolist() for x in (logp, old_logp, adv, v, v_old, ret, ent)), 0.2, 0.5, 0.01, clipped, w.tolist()
    )
    for name, expected in zip(("loss", "surrogate", "value", "entropy"), ref):
        assert out[name].item() == pytest.approx(expected, rel=1e-10, abs=1e-12), name
    # invalid samples may hold NaN: they must not matter
    nan_logp = logp.clone()
    nan_logp[w == 0] = float("nan")
    again = ppo_loss(nan_logp, old_logp, adv, v, v_old, ret, ent, weights=w, **kw)
    assert again["loss"].item() == pytest.approx(out["loss"].item(), rel=1e-12)


def test_log_prob_entropy_and_kl_match_torch_distributions():
    ac = ActorCritic(5, 3, [16], [16], "tanh", init_std=0.7)
    obs, actions = torch.randn(10, 5), torch.randn(10, 3)
    logp, ent, _, mean, std = ac.evaluate(obs, actions)
    dist_ = torch.distributions.Normal(mean, std)
    torch.testing.assert_close(logp, dist_.log_prob(actions).sum(-1))
    torch.testing.assert_close(ent, dist_.entropy().sum(-1))
    sampled, logp_act, value, _, _ = ac.act(obs)
    torch.testing.assert_close(logp_act, ac.evaluate(obs, sampled)[0])
    torch.testing.assert_close(value, ac.value(obs))
    mu2, s2 = mean + 0.1, std * 1.3
    kl_ref = torch.distributions.kl_divergence(dist_, torch.distributions.Normal(mu2, s2)).sum(-1)
    torch.testing.assert_close(gaussian_kl(mean, std, mu2, s2), kl_ref)


# --------------------------------------------------------------------------- actor-critic
def test_std_is_never_negative_or_nan():
    ac = ActorCritic(3, 2, [8], [8], "elu", init_std=1.0, min_std=0.2)
    torch.testing.assert_close(ac.std, torch.full((2,), 1.0))
    obs = torch.randn(4, 3)
    for raw in (-1e6, -80.0, 0.0, 80.0, 1e6):
        with torch.no_grad():
            ac.std_param.fill_(raw)
        assert torch.isfinite(ac.std).all() and (ac.std >= 0.2).all()
        actions, logp, value, mean, std = ac.act(obs)
        assert all(torch.isfinite(x).all() for x in (actions, logp, value, mean, std))
        assert all(torch.isfinite(x).all() for x in ac.evaluate(obs, actions))
    # min_std = 0: the absolute floor keeps log(std) finite
    ac0 = ActorCritic(3, 2, [8], [8], "relu", init_std=0.5, min_std=0.0)
    torch.testing.assert_close(ac0.std, torch.full((2,), 0.5))
    with torch.no_grad():
        ac0.std_param.fill_(-1e6)
    assert (ac0.std >= STD_FLOOR).all() and torch.isfinite(ac0.evaluate(obs, torch.zeros(4, 2))[0]).all()
    # init_std == min_std is allowed by the spec
    assert torch.isfinite(ActorCritic(3, 2, [8], [8], init_std=0.2, min_std=0.2).std).all()
    # fixed std: a buffer, not a parameter
    fixed = ActorCritic(3, 1, [8], [8], init_std=0.1, learn_std=False)
    assert not hasattr(fixed, "std_param") and "std_fixed" in dict(fixed.named_buffers())
    assert fixed.std.item() == pytest.approx(0.1)


def test_init_output_bias_and_from_spec():
    net = PolicyNet(hidden=[32], activation="leaky_relu", init_std=0.1, learn_std=False)
    ac = ActorCritic.from_spec(net, None, num_obs=1, num_actions=1, output_bias=[0.5])
    assert [m.out_features for m in ac.critic if isinstance(m, torch.nn.Linear)] == [32, 1]
    assert isinstance(ac.actor[1], torch.nn.LeakyReLU)
    out = ac.act_inference(torch.rand(100, 1))
    assert (out - 0.5).abs().max() < 0.05  # output gain 0.01: the mean starts at the bias
    # orthogonal init: W W^T = gain^2 I for a wide-to-narrow layer
    big = ActorCritic(64, 4, [32], [16], "elu")
    w = big.actor[-1].weight
    torch.testing.assert_close(w @ w.T, 1e-4 * torch.eye(4), atol=1e-7, rtol=0)
    w = big.actor[0].weight  # 32 x 64
    torch.testing.assert_close(w @ w.T, 2.0 * torch.eye(32), atol=1e-5, rtol=0)
    w = big.critic[-1].weight
    assert w.norm().item() == pytest.approx(1.0, rel=1e-5)
    with pytest.raises(ValueError):
        ActorCritic(3, 2, [8], [8], activation="swish")


# --------------------------------------------------------------------------- normaliser
def test_normalizer_matches_numpy_over_batches():
    rng = np.random.default_rng(3)
    norm = EmpiricalNormalization(4, eps=1e-2, clip=5.0)
    seen = []
    for size in (7, 1, 50, 13):
        x = rng.normal(loc=[1.0, -2.0, 0.0, 10.0], scale=[0.5, 3.0, 1e-3, 2.0], size=(size, 4))
        seen.append(x)
        norm.update(torch.as_tensor(x, dtype=torch.float32))
    allx = np.concatenate(seen)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-5, atol=1e-9)
    assert norm.count.item() == len(allx)
    x = torch.as_tensor(allx[:5], dtype=torch.float32)
    expected = np.clip((allx[:5] - allx.mean(0)) / (allx.std(0) + 1e-2), -5, 5)
    np.testing.assert_allclose(norm(x).numpy(), expected, rtol=1e-4, atol=1e-4)
    assert norm(torch.full((1, 4), 1e9)).max().item() == 5.0
    # non-finite rows and masked rows are ignored
    bad = torch.tensor([[float("nan"), 0, 0, 0], [float("inf"), 0, 0, 0], [0.0, 0, 0, 0]])
    norm.update(bad, mask=torch.tensor([1, 1, 0]))
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-6, atol=1e-6)
    # state travels with state_dict
    other = EmpiricalNormalization(4, eps=1e-2, clip=5.0)
    other.load_state_dict(norm.state_dict())
    torch.testing.assert_close(other(x), norm(x))


def _stats_worker(rank: int, world: int, init_file: str, data: np.ndarray, out: dict):
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        norm = EmpiricalNormalization(3)
        for chunk in np.array_split(data[rank::world], 3):  # each rank sees its own samples, in 3 batches
            norm.update(torch.as_tensor(chunk))
        norm.all_reduce_stats()
        extra = data[: 5 + rank]  # after a sync, new local samples must not be double counted
        norm.update(torch.as_tensor(extra))
        norm.all_reduce_stats()
        out[rank] = (norm.count.item(), norm.mean.numpy().copy(), norm.var.numpy().copy())
    finally:
        dist.destroy_process_group()


def test_normalizer_all_reduce_stats_two_ranks(tmp_path):
    data = np.random.default_rng(4).normal(size=(41, 3)) * [1.0, 5.0, 0.1] + [0.0, 3.0, -1.0]
    with mp.Manager() as manager:
        out = manager.dict()
        mp.spawn(_stats_worker, args=(2, str(tmp_path / "init"), data, out), nprocs=2, join=True)
        out = dict(out)
    everything = np.concatenate([data, data[:5], data[:6]])
    for rank in (0, 1):
        count, mean, var = out[rank]
        assert count == len(everything)
        np.testing.assert_allclose(mean, everything.mean(0), rtol=1e-10)
        np.testing.assert_allclose(var, everything.var(0), rtol=1e-10)


# --------------------------------------------------------------------------- storage
def test_minibatches_cover_every_sample_once_per_epoch_and_follow_the_seed():
    T, N = 5, 7  # 35 samples into 4 minibatches: sizes 9, 9, 9, 8
    s = RolloutStorage(N, T, 1, 1, "cpu")
    ids = torch.arange(T * N, dtype=torch.float32).reshape(T, N, 1)
    _fill(s, torch.zeros(T, N), torch.zeros(T, N), torch.zeros(T, N), torch.ones(T, N), obs=ids)

    def order(seed):
        batches = list(s.mini_batch_generator(4, 3, torch.Generator().manual_seed(seed)))
        assert len(batches) == 12 and sorted(len(b.obs) for b in batches[:4]) == [8, 9, 9, 9]
        epochs = [torch.cat([b.obs[:, 0] for b in batches[4 * e : 4 * e + 4]]) for e in range(3)]
        for e in epochs:
            assert sorted(e.long().tolist()) == list(range(T * N))
        return torch.stack(epochs)

    a, b, c = order(0), order(0), order(1)
    assert torch.equal(a, b) and not torch.equal(a, c) and not torch.equal(a[0], a[1])


# --------------------------------------------------------------------------- PPO
OBS, ACT = 4, 2
TARGET = torch.tensor([[1.0, -0.5], [0.0, 1.0], [-1.0, 0.5], [0.5, 0.0]])


def bandit_iteration(ppo: PPO, env_gen: torch.Generator, num_steps: int, poison=None):
    """A continuous bandit: obs ~ U(-1, 1)^4, reward = -|a - obs @ TARGET|^2, every step ends its episode."""
    n = ppo.storage.num_envs
    rewards = []
    for t in range(num_steps):
        obs = torch.rand(n, OBS, generator=env_gen) * 2 - 1
        if poison == "obs" and t == 2:
            obs[3, 1] = float("nan")
        actions = ppo.act(obs)
        reward = -((actions - obs @ TARGET) ** 2).sum(-1)
        if poison == "reward" and t == 1:
            reward[0] = float("nan")
        ppo.process_env_step(reward, torch.ones(n), torch.zeros(n), torch.ones(n))
        rewards.append(reward)
    ppo.compute_returns(torch.rand(n, OBS, generator=env_gen))
    return torch.stack(rewards), ppo.update()


def make_ppo(seed=0, num_envs=32, num_steps=8, noise_hold=1, **cfg) -> PPO:
    torch.manual_seed(seed)
    net = PolicyNet(hidden=[32, 32], activation="elu", init_std=1.0, min_std=0.05, noise_hold=noise_hold)
    return PPO.from_spec(net, None, Ppo(**cfg), num_envs, num_steps, OBS, ACT, "cpu", seed=seed)


def test_ppo_learns_a_continuous_bandit():
    ppo = make_ppo(num_envs=64, num_steps=16, learning_rate=3e-3, entropy_coef=0.0)
    gen = torch.Generator().manual_seed(0)
    probe = torch.rand(256, OBS, generator=gen) * 2 - 1

    def mean_error():
        return ((ppo.act_inference(probe) - probe @ TARGET) ** 2).sum(-1).mean().item()

    err0, returns = mean_error(), []
    for _ in range(30):
        rewards, stats = bandit_iteration(ppo, gen, 16)
        returns.append(rewards.mean().item())
        assert not stats["nan_restored"] and stats["skipped_steps"] == 0
    assert mean_error() < 0.05 * err0
    assert np.mean(returns[-3:]) > 0.3 * np.mean(returns[:3])  # rewards are negative: cost down by 70% at least
    assert ppo.actor_critic.std.max().item() < 0.6


@pytest.mark.skipif(
    shutil.which("c++") is None and shutil.which("g++") is None, reason="torch.compile on the CPU needs a C++ compiler"
)
def test_the_compiled_loss_trains_as_the_eager_one():
    # compile_loss: the forward pass, KL and loss as torch.compile'd functions; the same updates to float rounding
    torch.manual_seed(0)
    net = PolicyNet(hidden=[32, 32], activation="elu", init_std=1.0, min_std=0.05)
    params, logged = [], []
    for compiled in (False, True):
        ppo = PPO.from_spec(net, None, Ppo(schedule="adaptive"), 32, 8, OBS, ACT, "cpu", seed=3, compile_loss=compiled)
        ppo.actor_critic.load_state_dict(make_ppo(seed=3).actor_critic.state_dict())
        gen = torch.Generator().manual_seed(1)
        stats = [bandit_iteration(ppo, gen, 8)[1] for _ in range(3)]
        params.append(torch.cat([p.detach().flatten() for p in ppo.actor_critic.parameters()]))
        logged.append(torch.tensor([[float(s[k]) for k in ("loss", "kl", "grad_norm", "lr")] for s in stats]))
    torch.testing.assert_close(params[1], params[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(logged[1], logged[0], rtol=1e-4, atol=1e-7)


def test_nonfinite_rewards_and_obs_are_kept_out_of_the_batch():
    for poison in ("reward", "obs"):
        ppo = make_ppo()
        _, stats = bandit_iteration(ppo, torch.Generator().manual_seed(0), 8, poison=poison)
        assert int(stats["nonfinite_samples"]) == 1 and not stats["nan_restored"]
        assert stats["valid_fraction"].item() == pytest.approx(1 - 1 / (32 * 8))
        assert stats["skipped_steps"] == 0 and torch.isfinite(stats["loss"])
        assert all(torch.isfinite(p).all() for p in ppo.actor_critic.parameters())
        assert all(torch.isfinite(b).all() for b in ppo.obs_normalizer.buffers())


def _params(ppo: PPO):
    return [p.detach().clone() for p in ppo.actor_critic.parameters()]


def test_nan_loss_skips_the_step_and_nan_parameters_are_restored():
    ppo = make_ppo()
    gen = torch.Generator().manual_seed(0)
    bandit_iteration(ppo, gen, 8)  # one normal update, so the optimiser has state
    # (1) a NaN that bypasses the storage's checks (a bug upstream): the one minibatch per epoch holding it
    # is skipped, the others train
    before = _params(ppo)
    real_compute = ppo.storage.compute_returns

    def poisoned(*args):
        real_compute(*args)
        ppo.storage.returns[0, 0] = float("nan")

    ppo.storage.compute_returns = poisoned
    _, stats = bandit_iteration(ppo, gen, 8)
    ppo.storage.compute_returns = real_compute
    assert stats["skipped_steps"] == ppo.cfg.epochs == ppo.skipped_steps and not stats["nan_restored"]
    assert torch.isfinite(stats["loss"]) and any(not torch.equal(a, b) for a, b in zip(before, _params(ppo)))
    assert all(torch.isfinite(p).all() for p in ppo.actor_critic.parameters())
    # (2) a step that leaves NaN in a parameter: the whole update is undone, optimiser state included
    before = _params(ppo)
    opt_before = {k: v.clone() for k, v in ppo.optimizer.state[ppo.optimizer.param_groups[0]["params"][0]].items()}
    real_step, calls = ppo.optimizer.step, []

    def bad_step(*args, **kwargs):
        real_step(*args, **kwargs)
        calls.append(1)
        if len(calls) == 3:
            with torch.no_grad():
                ppo.actor_critic.std_param.fill_(float("nan"))

    ppo.optimizer.step = bad_step
    _, stats = bandit_iteration(ppo, gen, 8)
    del ppo.optimizer.step
    assert stats["nan_restored"] and ppo.nan_restores == 1
    for a, b in zip(before, _params(ppo)):
        assert torch.equal(a, b)
    opt_after = ppo.optimizer.state[ppo.optimizer.param_groups[0]["params"][0]]
    for k, v in opt_before.items():
        assert torch.equal(v, opt_after[k])
    # training goes on normally afterwards
    _, stats = bandit_iteration(ppo, gen, 8)
    assert not stats["nan_restored"] and all(torch.isfinite(p).all() for p in ppo.actor_critic.parameters())


def test_adaptive_learning_rate_rule():
    def rule(lr: float, kl: float, desired: float) -> float:  # rsl_rl's, on the host
        if not math.isfinite(kl):
            return lr
        if kl > 2.0 * desired:
            return max(1e-5, lr / 1.5)
        if 0.0 < kl < desired / 2.0:
            return min(1e-2, lr * 1.5)
        return lr  # in between, or exactly zero: unchanged

    cases = [
        (1e-3, 0.05),
        (1e-3, 0.001),
        (1e-3, 0.01),
        (1e-3, 0.0),
        (1.1e-5, 1.0),
        (9e-3, 1e-6),
        (1e-3, float("nan")),
        (1e-3, float("inf")),
        (1e-3, 0.02),
        (1e-3, 0.005),
    ]
    for lr, kl in cases:
        got = adaptive_lr(torch.tensor(lr, dtype=torch.float64), torch.tensor(kl, dtype=torch.float64), 0.01)
        assert float(got) == pytest.approx(rule(lr, kl, 0.01), rel=1e-12), (lr, kl)
    ppo = make_ppo(schedule="adaptive", learning_rate=1e-3, desired_kl=1e-6)  # any real step exceeds this KL
    _, stats = bandit_iteration(ppo, torch.Generator().manual_seed(0), 8)
    # the learning rate lives on the device in float32, so its floor is float32(1e-5)
    assert float(torch.tensor(1e-5)) <= stats["lr"] < 1e-3 and float(ppo.optimizer.param_groups[0]["lr"]) == stats["lr"]


def test_grad_reducer_hook_is_called_before_clipping():
    seen = []

    def reducer(params):
        params = list(params)
        assert all(p.grad is not None for p in params)
        seen.append(torch.sqrt(sum((p.grad**2).sum() for p in params)).item())

    ppo = make_ppo(max_grad_norm=1e-3)
    ppo.grad_reducer = reducer
    _, stats = bandit_iteration(ppo, torch.Generator().manual_seed(0), 8)
    assert len(seen) == ppo.cfg.epochs * ppo.cfg.minibatches
    assert min(seen) > 1e-3  # the hook saw the unclipped gradients
    assert stats["grad_norm"].item() == pytest.approx(np.mean(seen), rel=1e-4)


def test_checkpoint_resume_continues_exactly():
    def run(iterations, resume_after=None):
        ppo, gen = make_ppo(seed=5), torch.Generator().manual_seed(9)
        for i in range(iterations):
            if i == resume_after:
                state = {"ppo": ppo.state_dict(), "env": gen.get_state()}
                ppo, gen = make_ppo(seed=123), torch.Generator()  # a fresh process with another seed
                ppo.load_state_dict(state["ppo"])
                gen.set_state(state["env"])
            bandit_iteration(ppo, gen, 8)
        return ppo

    a, b = run(3), run(3, resume_after=2)
    _assert_same_learner(a, b)


def test_a_checkpoint_loads_into_the_optimiser_tensors_a_graph_holds():
    """A captured update graph reads and writes Adam's state tensors by address: loading a checkpoint
    must fill those tensors, not replace them."""
    trained = make_ppo(seed=5)
    bandit_iteration(trained, torch.Generator().manual_seed(9), 8)
    ppo = make_ppo(seed=123)
    held = [t for state in ppo.optimizer.state.values() for t in state.values()]
    ppo.load_state_dict(trained.state_dict())
    loaded = [t for state in ppo.optimizer.state.values() for t in state.values()]
    assert all(a is b for a, b in zip(held, loaded, strict=True))
    expected = [t for state in trained.optimizer.state.values() for t in state.values()]
    assert all(torch.equal(a, b) for a, b in zip(loaded, expected, strict=True))
    assert all(t.dtype == torch.float32 for state in ppo.optimizer.state.values() for t in [state["step"]])


def _assert_same_learner(a: PPO, b: PPO) -> None:
    for p, q in zip(a.actor_critic.state_dict().values(), b.actor_critic.state_dict().values()):
        assert torch.equal(p, q)
    for p, q in zip(a.obs_normalizer.buffers(), b.obs_normalizer.buffers()):
        assert torch.equal(p, q)
    assert a.lr == b.lr


def test_held_noise_is_kept_for_noise_hold_acts_and_resumes_exactly():
    ppo = make_ppo(seed=1, num_envs=4, num_steps=7, noise_hold=3)
    obs = torch.rand(4, OBS)
    noises = []
    for _ in range(7):
        ppo.act(obs)
        _, actions, log_prob, _, mean, std = ppo._pending
        noises.append((actions - mean) / std)
        # the stored log-prob is the action's under pi(.|obs), held noise or not
        torch.testing.assert_close(log_prob, gaussian_log_prob(actions, mean, std))
        ppo.process_env_step(torch.zeros(4), torch.zeros(4), torch.zeros(4), torch.ones(4))
    for i in range(7):  # a new draw at acts 0, 3, 6 and the same one in between
        assert torch.allclose(noises[i], noises[i - i % 3], atol=1e-5), i
    assert not torch.allclose(noises[0], noises[3]) and not torch.allclose(noises[3], noises[6])

    # a checkpoint taken inside a hold continues that hold
    def run(iterations, resume_after=None):
        ppo, gen = make_ppo(seed=5, noise_hold=3), torch.Generator().manual_seed(9)
        for i in range(iterations):
            if i == resume_after:
                state = ppo.state_dict()
                ppo = make_ppo(seed=123, noise_hold=3)
                ppo.load_state_dict(state)
            bandit_iteration(ppo, gen, 8)  # 8 acts per iteration: the holds straddle iterations
        return ppo

    _assert_same_learner(run(3), run(3, resume_after=2))


def test_bounds_loss_hand_computed():
    mean = torch.tensor([[0.05, 0.5], [0.3, 1.2], [-0.2, 0.9]], dtype=torch.float64)
    low, high = torch.tensor([0.1, 0.0], dtype=torch.float64), torch.tensor([1.0, 1.0], dtype=torch.float64)
    # per sample: 0.05^2 + 0 | 0 + 0.2^2 | 0.3^2 + 0  ->  0.0025, 0.04, 0.09
    assert bounds_loss(mean, low, high).item() == pytest.approx((0.0025 + 0.04 + 0.09) / 3, rel=1e-12)
    weights = torch.tensor([1.0, 0.0, 1.0], dtype=torch.float64)
    assert bounds_loss(mean, low, high, weights).item() == pytest.approx((0.0025 + 0.09) / 2, rel=1e-12)
    assert bounds_loss(mean.clamp(0.1, 1.0), low, high).item() == 0.0


@pytest.mark.parametrize("coef", [0.0, 10.0])
def test_bounds_loss_brings_a_clamped_mean_back(coef):
    """The CPG period's trap: the env clamps the action to [0.1, 1.0], so a mean far below 0.1 gets the same
    reward for every sample and no surrogate gradient. The bounds loss brings it back; then the surrogate
    finds the best action (0.3) inside the range."""
    torch.manual_seed(0)
    net = PolicyNet(hidden=[16], activation="elu", init_std=0.05, learn_std=False)
    n, steps = 64, 8
    ppo = PPO.from_spec(
        net,
        None,
        Ppo(learning_rate=3e-3, bounds_loss_coef=coef),
        n,
        steps,
        1,
        1,
        "cpu",
        output_bias=[-0.4],
        normalize_obs=False,
        seed=0,
        action_bounds=([0.1], [1.0]),
    )
    obs = torch.ones(n, 1)
    for _ in range(60):
        for _ in range(steps):
            period = ppo.act(obs).clamp(0.1, 1.0)
            ppo.process_env_step(-((period - 0.3) ** 2).squeeze(-1), torch.ones(n), torch.zeros(n), torch.ones(n))
        ppo.compute_returns(obs)
        stats = ppo.update()
    mean = ppo.act_inference(obs[:1]).item()
    if coef == 0.0:
        assert mean < 0.0 and stats["bounds"] == 0.0  # still trapped; the loss term is off
    else:
        assert mean == pytest.approx(0.3, abs=0.03)
        assert stats["bounds"] < 1e-4


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_rollout_has_no_host_sync_and_update_works():
    net = PolicyNet(hidden=[32, 32], init_std=1.0, min_std=0.05)
    n, steps, dev = 256, 8, torch.device("cuda")
    ppo = PPO.from_spec(net, None, Ppo(schedule="adaptive"), n, steps, OBS, ACT, dev, seed=0)
    gen, target = torch.Generator(device=dev).manual_seed(0), TARGET.to(dev)
    ones, zeros = torch.ones(n, device=dev), torch.zeros(n, dtype=torch.int32, device=dev)
    for _ in range(3):
        torch.cuda.synchronize()
        torch.cuda.set_sync_debug_mode("error")  # any host sync in the hot loop raises
        try:
            for _ in range(steps):
                obs = torch.rand(n, OBS, generator=gen, device=dev) * 2 - 1
                actions = ppo.act(obs)
                reward = -((actions - obs @ target) ** 2).sum(-1)
                ppo.process_env_step(reward, ones, zeros, zeros + 1)
            ppo.compute_returns(obs)
        finally:
            torch.cuda.set_sync_debug_mode(0)
        stats = ppo.update()
        assert not stats["nan_restored"] and torch.isfinite(stats["loss"]) and stats["loss"].device.type == "cuda"
    state = ppo.state_dict()
    ppo.load_state_dict(state)


def test_misuse_is_reported():
    ppo = make_ppo()
    with pytest.raises(RuntimeError):
        ppo.update()  # empty storage
    with pytest.raises(RuntimeError):
        ppo.process_env_step(torch.zeros(32), torch.zeros(32))
    ppo.act(torch.zeros(32, OBS))
    with pytest.raises(RuntimeError):
        ppo.act(torch.zeros(32, OBS))
    ppo.process_env_step(torch.zeros(32), torch.zeros(32))
    for _ in range(7):
        ppo.act(torch.zeros(32, OBS))
        ppo.process_env_step(torch.zeros(32), torch.zeros(32))
    with pytest.raises(RuntimeError):
        ppo.update()  # full, but no compute_returns yet
    ppo.compute_returns(torch.zeros(32, OBS))
    assert not ppo.update()["nan_restored"]


def test_graphed_runs_op_by_op_once_then_captures_once_and_replays():
    """The call pattern of every CUDA graph here (the rollout's, the updates'), with a stand-in capture;
    tests/test_gpu.py checks real graphs against the ops."""
    calls = []

    def fn():
        calls.append("fn")
        return "eager result"

    class Graph:
        def replay(self):
            calls.append("replay")

    def fake_capture(f, generators):
        calls.append("capture")
        return Graph(), "the graph's tensors"

    graphed = Graphed("the thing", fn, [], fake_capture)
    assert graphed() == "eager result" and graphed.graph is None  # lazy inits stay out of the graph
    assert graphed() == "the graph's tensors" and calls == ["fn", "capture", "replay"]
    assert graphed() == "the graph's tensors" and calls == ["fn", "capture", "replay", "replay"]

    def failing_capture(f, generators):
        raise RuntimeError("operation not permitted when stream is capturing")

    graphed = Graphed("the thing", fn, [], failing_capture)
    graphed()
    with pytest.raises(GraphCaptureError, match=r"capturing the thing into a CUDA graph failed \(operation not"):
        graphed()


def test_collector_held_collects_first_and_holds_the_collector_off():
    """The guard every capture runs under (tests/test_gpu.py has the failure it prevents)."""
    import gc
    import weakref

    class Cycle:
        pass

    garbage = Cycle()
    garbage.me = garbage
    alive = weakref.ref(garbage)
    del garbage
    assert gc.isenabled()
    with collector_held():
        assert alive() is None  # collected before the block
        assert not gc.isenabled()
    assert gc.isenabled()
    gc.disable()
    try:
        with collector_held():
            pass
        assert not gc.isenabled()  # a collector held off outside stays off
    finally:
        gc.enable()


if __name__ == "__main__":  # pragma: no cover
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    raise SystemExit(pytest.main([__file__, "-q"]))
