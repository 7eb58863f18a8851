"""The learner's rsl_rl-style options (policy.*.std_type / init, ppo.normalizer_update / grad_clip / shuffle /
advantage_norm), each against what it computes: a hand computation or rsl_rl's own module where that is
the reference; none of them adds a host sync to the update; and none changes a shipped spec's hash."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from gaitspec import GaitSpec
from gaitspec.learning import PolicyNet, Ppo
from hgait_warp.ppo import PPO, ActorCritic, EmpiricalNormalization, RolloutStorage
from hgait_warp.ppo.modules import gaussian_log_prob, mlp

OBS, ACT = 4, 2


pytestmark = pytest.mark.usefixtures("one_thread")


def make_ppo(num_envs=16, num_steps=6, net=None, **cfg) -> PPO:
    torch.manual_seed(0)
    net = net or PolicyNet(hidden=[16, 16], init_std=1.0, min_std=0.2)
    return PPO.from_spec(net, None, Ppo(**cfg), num_envs, num_steps, OBS, ACT, "cpu", seed=0)


def rollout(ppo: PPO, gen: torch.Generator, scale: float = 1.0) -> list[torch.Tensor]:
    """A bandit rollout (reward -|a - obs[:2]|^2, every step ends its episode); returns the raw observations."""
    n, seen = ppo.storage.num_envs, []
    for _ in range(ppo.storage.num_steps):
        obs = (torch.rand(n, OBS, generator=gen) * 2 - 1) * scale + 3.0
        seen.append(obs)
        actions = ppo.act(obs)
        ppo.process_env_step(-((actions - obs[:, :ACT]) ** 2).sum(-1), torch.ones(n), torch.zeros(n), torch.ones(n))
    ppo.compute_returns(obs)
    return seen


# --------------------------------------------------------------------------- std_type
def test_scalar_std_is_the_parameter_clamped_at_the_floor_and_its_gradient_is_the_stds():
    ac = ActorCritic(3, 2, [8], [8], init_std=1.0, min_std=0.2, std_type="scalar")
    torch.testing.assert_close(ac.std_param.detach(), torch.ones(2))  # no transform: raw = std
    with torch.no_grad():
        ac.std_param.copy_(torch.tensor([0.7, 0.05]))
    torch.testing.assert_close(ac.std, torch.tensor([0.7, 0.2]))  # the second below the floor
    # d log N(a; mu, s) / d s = (a - mu)^2 / s^3 - 1 / s, by hand; zero where the floor holds
    obs, actions = torch.randn(5, 3), torch.randn(5, 2)
    log_prob, *_ = ac.evaluate(obs, actions)
    log_prob.sum().backward()
    mu = ac.actor(obs).detach()
    by_hand = ((actions[:, 0] - mu[:, 0]) ** 2 / 0.7**3 - 1 / 0.7).sum()
    torch.testing.assert_close(ac.std_param.grad, torch.stack([by_hand, torch.tensor(0.0)]), rtol=1e-5, atol=1e-6)


def test_softplus_std_moves_sigmoid_raw_as_far_as_the_scalar_std_per_gradient():
    # The chain rule the two parameterisations differ by: d std / d raw = sigmoid(raw) for softplus, 1 for
    # scalar; at std 1.0 over a 0.2 floor sigmoid(raw) = 1 - exp(-0.8).
    soft = ActorCritic(3, 2, [8], [8], init_std=1.0, min_std=0.2, std_type="softplus")
    scalar = ActorCritic(3, 2, [8], [8], init_std=1.0, min_std=0.2, std_type="scalar")
    for ac in (soft, scalar):
        ac.std.sum().backward()
    torch.testing.assert_close(soft.std_param.grad, torch.full((2,), 1 - math.exp(-0.8)))
    torch.testing.assert_close(scalar.std_param.grad, torch.ones(2))


def test_scalar_std_matches_rsl_rl_gaussian_distribution():
    dist = pytest.importorskip("rsl_rl.modules.distribution")
    ours = ActorCritic(3, 2, [8], [8], init_std=0.8, min_std=0.2, std_type="scalar")
    theirs = dist.GaussianDistribution(2, init_std=0.8, std_range=(0.2, 1e6))
    for raw in (torch.tensor([0.5, 0.1]), torch.tensor([1.3, 0.9])):
        with torch.no_grad():
            ours.std_param.copy_(raw)
            theirs.std_param.copy_(raw)
        mean = torch.randn(4, 2)
        theirs.update(mean)
        torch.testing.assert_close(ours.std.expand_as(mean), theirs.std)
        actions = torch.randn(4, 2)
        torch.testing.assert_close(gaussian_log_prob(actions, mean, ours.std.expand_as(mean)), theirs.log_prob(actions))


def test_std_type_and_init_from_spec_and_bad_values():
    net = PolicyNet(hidden=[8], init_std=0.5, min_std=0.1, std_type="scalar", init="torch")
    ac = ActorCritic.from_spec(net, None, 3, 2)
    assert ac.std_type == "scalar" and ac.std_param.tolist() == [0.5, 0.5]
    with pytest.raises(ValueError, match="std_type"):
        ActorCritic(3, 2, [8], [8], std_type="log")
    with pytest.raises(ValueError, match="init"):
        mlp(3, [8], 2, "elu", 1.0, init="xavier")
    with pytest.raises(ValueError):
        PolicyNet(hidden=[8], std_type="log")


# --------------------------------------------------------------------------- init
def test_torch_init_is_nn_linears_own_and_rsl_rls_mlp():
    torch.manual_seed(7)
    ours = mlp(5, [16, 16], 3, "leaky_relu", 0.01, init="torch")
    torch.manual_seed(7)
    reference = [torch.nn.Linear(5, 16), torch.nn.Linear(16, 16), torch.nn.Linear(16, 3)]  # the same draws
    linears = [m for m in ours if isinstance(m, torch.nn.Linear)]
    for a, b in zip(linears, reference, strict=True):
        assert torch.equal(a.weight, b.weight) and torch.equal(a.bias, b.bias)
    assert linears[-1].bias.abs().max() > 0  # not the orthogonal init's zero bias
    rsl_mlp = pytest.importorskip("rsl_rl.modules.mlp")
    torch.manual_seed(7)
    theirs = [m for m in rsl_mlp.MLP(5, 3, [16, 16], "lrelu") if isinstance(m, torch.nn.Linear)]
    for a, b in zip(linears, theirs, strict=True):
        assert torch.equal(a.weight, b.weight) and torch.equal(a.bias, b.bias)


# --------------------------------------------------------------------------- monotone
@pytest.mark.parametrize("direction", ["decreasing", "increasing"])
def test_a_monotone_actor_is_the_abs_weight_net_and_never_turns(direction):
    torch.manual_seed(3)
    net = mlp(1, [16, 16], 1, "leaky_relu", 0.01, monotone=direction)
    with torch.no_grad():  # weights of either sign, as training leaves the raw parameters
        for p in net.parameters():
            p.copy_(torch.randn_like(p))
    x = torch.linspace(-6.0, 6.0, 2001).unsqueeze(1)
    y = net(x).squeeze(1).detach().double().numpy()
    # float64 reference, by hand: h <- act(h |W|^T + b), the last layer's sign the direction
    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    h = x.double().numpy()
    for i, layer in enumerate(linears):
        last = i == len(linears) - 1
        w, b = np.abs(layer.weight.detach().double().numpy()), layer.bias.detach().double().numpy()
        h = (-1.0 if last and direction == "decreasing" else 1.0) * h @ w.T + b
        h = h if last else np.where(h > 0, h, 0.01 * h)
    np.testing.assert_allclose(y, h[:, 0], rtol=1e-5, atol=1e-5)
    steps = np.diff(h[:, 0])
    assert (steps <= 0).all() if direction == "decreasing" else (steps >= 0).all()
    assert np.abs(steps).max() > 1e-3  # monotone, not flat


def test_a_monotone_cpg_policy_starts_with_its_hinges_spread_and_its_critic_free():
    torch.manual_seed(0)
    ac = ActorCritic.from_spec(PolicyNet(hidden=[64], init_std=0.2, monotone="decreasing"), None, 1, 1, [0.5])
    first = ac.actor[0]
    knots = (-first.bias / first.weight.abs().squeeze(1)).detach()
    assert knots.min() >= -2.0 - 1e-5 and knots.max() <= 2.0 + 1e-5 and knots.std() > 0.5
    period = ac.act_inference(torch.linspace(-3, 3, 61).unsqueeze(1)).squeeze(1).detach()
    assert (period.diff() <= 0).all() and (period - 0.5).abs().max() < 0.05  # starts near its bias
    assert not any(isinstance(m, type(first)) for m in ac.critic)
    assert all(type(m) is torch.nn.Linear for m in mlp(1, [8], 1, "elu", 1.0) if isinstance(m, torch.nn.Linear))
    with pytest.raises(ValueError, match="monotone"):
        mlp(1, [8], 1, "elu", 1.0, monotone="convex")


def test_only_the_cpg_policy_may_be_monotone():
    from pydantic import ValidationError

    from gaitspec.learning import Policy

    with pytest.raises(ValidationError, match=r"low\.monotone must be 'none'"):
        Policy(low=PolicyNet(hidden=[8], monotone="decreasing"))
    assert Policy(high=PolicyNet(hidden=[8], monotone="decreasing")).high.monotone == "decreasing"


# --------------------------------------------------------------------------- normalizer_update
def test_normalizer_update_after_the_update_uses_one_set_of_statistics_per_rollout():
    ppo = make_ppo(normalizer_update="update")
    gen = torch.Generator().manual_seed(0)
    norm = ppo.obs_normalizer
    first = rollout(ppo, gen)
    # the whole first rollout was normalised by the empty statistics (mean 0, std 1): stored as seen
    torch.testing.assert_close(ppo.storage.obs, (torch.stack(first) / (1 + norm.eps)).clamp(-5, 5))
    ppo.update()
    second = rollout(ppo, gen)
    # ... and the second by the first rollout's statistics alone (numpy, population variance)
    x = torch.cat(first).double().numpy()
    mean, std = x.mean(0), x.std(0)
    expected = ((torch.stack(second).double().numpy() - mean) / (std + norm.eps)).clip(-5, 5)
    np.testing.assert_allclose(ppo.storage.obs.numpy(), expected, rtol=1e-5, atol=1e-5)
    ppo.update()
    x = torch.cat(first + second).double().numpy()
    np.testing.assert_allclose(norm.mean.numpy(), x.mean(0), rtol=1e-10)
    np.testing.assert_allclose(norm._std.numpy(), x.std(0), rtol=1e-6)


def test_normalizer_update_matches_rsl_rl_empirical_normalization():
    rsl = pytest.importorskip("rsl_rl.modules.normalization")
    gen = torch.Generator().manual_seed(1)
    ours, theirs = EmpiricalNormalization(3, clip=1e9), rsl.EmpiricalNormalization(3)
    for size in (40, 7, 300):
        batch = torch.randn(size, 3, generator=gen) * torch.tensor([0.1, 2.0, 30.0]) + 5.0
        ours.update(batch, refresh=False)
        theirs.update(batch)
        ours.refresh()
        probe = torch.randn(10, 3, generator=gen) * 10
        torch.testing.assert_close(ours(probe), theirs(probe), rtol=1e-4, atol=1e-5)


def test_normalizer_without_refresh_keeps_its_forward():
    norm = EmpiricalNormalization(2)
    norm.update(torch.tensor([[1.0, 2.0], [3.0, 6.0]]))
    before = norm(torch.ones(1, 2))
    norm.update(torch.tensor([[100.0, -50.0]]), refresh=False)
    torch.testing.assert_close(norm(torch.ones(1, 2)), before)
    norm.refresh()
    assert not torch.allclose(norm(torch.ones(1, 2)), before)


# --------------------------------------------------------------------------- grad_clip
@pytest.mark.parametrize("mode", ["global", "per_network"])
def test_grad_clip_bounds_the_right_groups(mode):
    ppo = make_ppo(grad_clip=mode, max_grad_norm=1e-3)
    ac = ppo.actor_critic
    actor = [p for n, p in ac.named_parameters() if not n.startswith("critic.")]
    critic = list(ac.critic.parameters())
    seen: list[tuple[float, float]] = []
    step = ppo.optimizer.step

    def recording_step(*args, **kwargs):  # the gradients as Adam gets them, after clipping
        norm = lambda ps: math.sqrt(sum(float((p.grad**2).sum()) for p in ps))
        seen.append((norm(actor), norm(critic)))
        return step(*args, **kwargs)

    ppo.optimizer.step = recording_step
    rollout(ppo, torch.Generator().manual_seed(0), scale=10.0)
    stats = ppo.update()
    assert len(seen) == ppo.cfg.epochs * ppo.cfg.minibatches
    for a, c in seen:
        if mode == "global":
            assert math.hypot(a, c) == pytest.approx(1e-3, rel=1e-4)
        else:  # each network's own norm at the bound (both far above it unclipped)
            assert a == pytest.approx(1e-3, rel=1e-4) and c == pytest.approx(1e-3, rel=1e-4)
    assert stats["grad_norm"] > 1e-2  # logged: the norm before clipping
    assert {id(p) for group in ppo._network_params() for p in group} == {id(p) for p in ac.parameters()}


# --------------------------------------------------------------------------- shuffle
def test_shuffle_once_gives_every_epoch_the_same_minibatches():
    T, N = 5, 7
    s = RolloutStorage(N, T, 1, 1, "cpu")
    s.obs.copy_(torch.arange(T * N, dtype=torch.float32).reshape(T, N, 1))
    once = list(s.mini_batch_generator(4, 3, torch.Generator().manual_seed(0), reshuffle=False))
    epochs = [torch.cat([b.obs[:, 0] for b in once[4 * e : 4 * e + 4]]) for e in range(3)]
    assert torch.equal(epochs[0], epochs[1]) and torch.equal(epochs[0], epochs[2])
    assert sorted(epochs[0].long().tolist()) == list(range(T * N))
    # the first epoch is the per-epoch shuffle's first epoch (the same draw)
    every = list(s.mini_batch_generator(4, 3, torch.Generator().manual_seed(0)))
    assert torch.equal(torch.cat([b.obs[:, 0] for b in every[:4]]), epochs[0])


# --------------------------------------------------------------------------- advantage_norm
def test_rollout_advantage_stats_are_those_of_the_valid_samples():
    ppo = make_ppo(advantage_norm="rollout")
    rollout(ppo, torch.Generator().manual_seed(0))
    ppo.storage.valid[0, :5] = 0.0
    ppo.storage.advantages[0, :5] = 1e6  # masked: must not count
    mean, std = ppo._rollout_advantage_stats()
    keep = ppo.storage.advantages[ppo.storage.valid > 0].double().numpy()
    assert float(mean) == pytest.approx(keep.mean(), rel=1e-5)
    assert float(std) == pytest.approx(keep.std(ddof=1), rel=1e-5)


@pytest.mark.parametrize("mode", ["minibatch", "rollout"])
def test_advantage_norm_changes_the_update_only_where_it_should(mode):
    # one minibatch: a minibatch is the rollout, so both modes take the same steps
    a, b = make_ppo(minibatches=1, advantage_norm=mode), make_ppo(minibatches=1)
    for ppo in (a, b):
        rollout(ppo, torch.Generator().manual_seed(0))
        ppo.update()
    for x, y in zip(a.actor_critic.parameters(), b.actor_critic.parameters()):
        torch.testing.assert_close(x, y)
    # four minibatches: each has its own mean and std, which the rollout's replace
    c, d = make_ppo(minibatches=4, advantage_norm=mode), make_ppo(minibatches=4)
    for ppo in (c, d):
        rollout(ppo, torch.Generator().manual_seed(0))
        ppo.update()
    same = all(torch.equal(x, y) for x, y in zip(c.actor_critic.parameters(), d.actor_critic.parameters()))
    assert same == (mode == "minibatch")


# --------------------------------------------------------------------------- no host sync, learning, hash
RSL_LIKE = {
    "normalizer_update": "update",
    "grad_clip": "per_network",
    "shuffle": "once",
    "advantage_norm": "rollout",
    "schedule": "adaptive",
}


def test_the_update_takes_no_host_sync_with_every_option_on(monkeypatch):
    # A CPU stand-in for torch.cuda's sync check: reading a tensor's value on the host raises.
    net = PolicyNet(hidden=[16, 16], init_std=1.0, min_std=0.2, std_type="scalar", init="torch")
    ppo = make_ppo(net=net, **RSL_LIKE)
    rollout(ppo, torch.Generator().manual_seed(0))

    def refuse(*_args, **_kwargs):
        raise AssertionError("host sync in the update's steps")

    for name in ("item", "tolist", "__bool__", "__float__", "__int__", "numpy"):
        monkeypatch.setattr(torch.Tensor, name, refuse)
    sums, steps = ppo._optimise()
    monkeypatch.undo()
    assert int(steps) == ppo.cfg.epochs * ppo.cfg.minibatches and torch.isfinite(sums["loss"])


def test_every_option_on_still_learns_the_bandit():
    net = PolicyNet(hidden=[32, 32], init_std=1.0, min_std=0.05, std_type="scalar", init="torch")
    ppo = make_ppo(num_envs=64, num_steps=16, net=net, learning_rate=3e-3, **RSL_LIKE)
    gen = torch.Generator().manual_seed(0)
    first = None
    for _ in range(30):
        rollout(ppo, gen)
        reward = ppo.storage.rewards.mean().item()
        first = reward if first is None else first
        stats = ppo.update()
        assert not stats["nan_restored"]
    assert reward > 0.3 * first  # rewards are negative: the cost is down by 70 % at least


def test_new_options_stay_out_of_the_hash_at_their_v1_values():
    # A field added later stays out of the hash while it holds the value that trains as before it existed
    # (V1_VALUES), so shipped runs keep their provenance hash; any other value changes the hash.
    from gaitspec.models import V1_VALUES

    base = GaitSpec.model_validate(
        {
            "name": "x",
            "controller": "end_to_end",
            "policy": {
                "low": {"hidden": [128, 128], "init_std": 1.0, "min_std": 0.2, **V1_VALUES["PolicyNet"]},
                "high": {"hidden": [128], "init_std": 0.1, "learn_std": False, **V1_VALUES["PolicyNet"]},
            },
            "ppo": V1_VALUES["Ppo"],
        }
    )
    dumped = base.model_dump_json(exclude=base._unset_since_v1())
    for field in (*V1_VALUES["Policy"], *V1_VALUES["PolicyNet"], *V1_VALUES["Ppo"], *V1_VALUES["Term"]):
        assert f'"{field}"' not in dumped, field
    hierarchical = base.model_copy(update={"controller": "hierarchical"})
    seeing = hierarchical.model_copy(
        update={"policy": hierarchical.policy.model_copy(update={"low_observes_command": True})}
    )
    assert seeing.hash() != hierarchical.hash()
    leg_phase = base.costs.leg_phase.model_copy(update={"initial_weight": 600.0})
    changed = base.model_copy(update={"costs": base.costs.model_copy(update={"leg_phase": leg_phase})})
    assert changed.hash() != base.hash()
    torque = base.costs.torque.model_copy(update={"initial_weight": 0.1})
    assert base.model_copy(update={"costs": base.costs.model_copy(update={"torque": torque})}).hash() != base.hash()
    for field, value in [
        ("normalizer_update", "update"),
        ("grad_clip", "per_network"),
        ("shuffle", "once"),
        ("advantage_norm", "rollout"),
    ]:
        changed = base.model_copy(update={"ppo": base.ppo.model_copy(update={field: value})})
        assert changed.hash() != base.hash(), field
    for field, value in [("std_type", "scalar"), ("init", "torch")]:
        low = base.policy.low.model_copy(update={field: value})
        changed = base.model_copy(update={"policy": base.policy.model_copy(update={"low": low})})
        assert changed.hash() != base.hash(), field


# --------------------------------------------------------------------------- cpg.initial_amplitude
def test_initial_amplitude_is_the_amplitude_outputs_bias_and_out_of_the_hash_at_zero():
    from gaitspec import load_spec
    from hgait_warp.training.learners import make_learners

    # multigait-robust: the paper's CPG defaults (multigait's spec sets the amplitude's own)
    spec = load_spec(Path(__file__).resolve().parents[1] / "specs" / "multigait-robust.yaml")
    torch.manual_seed(0)
    low_default, _ = make_learners(spec, 4, "cpu")
    swinging = spec.model_copy(update={"cpg": spec.cpg.model_copy(update={"initial_amplitude": 0.5})})
    torch.manual_seed(0)
    low, _ = make_learners(swinging, 4, "cpu")
    out = low.actor_critic.actor[-1]
    torch.testing.assert_close(out.bias, torch.tensor([0.5, 0.0, 0.0, 0.0, 0.0]))
    torch.testing.assert_close(out.weight, low_default.actor_critic.actor[-1].weight)  # only the bias differs
    torch.testing.assert_close(low_default.actor_critic.actor[-1].bias, torch.zeros(5))  # orthogonal init: zero
    assert "initial_amplitude" not in spec.model_dump_json(exclude=spec._unset_since_v1())
    assert swinging.hash() != spec.hash()
    with pytest.raises(ValueError, match="cpg.initial_amplitude: an end_to_end controller"):
        GaitSpec.model_validate({"name": "x", "controller": "end_to_end", "cpg": {"initial_amplitude": 0.5}})


# --------------------------------------------------------------------------- cpg.amplitude_std
@pytest.mark.parametrize("std_type", ["softplus", "scalar"])
def test_amplitude_std_is_the_amplitude_outputs_own_initial_std_and_out_of_the_hash_unset(std_type):
    from gaitspec import load_spec
    from hgait_warp.training.learners import make_learners

    # multigait-robust: the paper's CPG defaults (multigait's spec sets the amplitude's own)
    spec = load_spec(Path(__file__).resolve().parents[1] / "specs" / "multigait-robust.yaml")
    low_net = spec.policy.low.model_copy(update={"std_type": std_type})
    spec = spec.model_copy(update={"policy": spec.policy.model_copy(update={"low": low_net})})
    quiet = spec.model_copy(update={"cpg": spec.cpg.model_copy(update={"amplitude_std": 0.25})})
    low, _ = make_learners(quiet, 4, "cpu")
    torch.testing.assert_close(low.actor_critic.std, torch.tensor([0.25, 1.0, 1.0, 1.0, 1.0]))
    low_default, _ = make_learners(spec, 4, "cpu")
    torch.testing.assert_close(low_default.actor_critic.std, torch.ones(5))
    assert "amplitude_std" not in spec.model_dump_json(exclude=spec._unset_since_v1())
    assert quiet.hash() != spec.hash()


def test_amplitude_std_spec_errors_name_the_field():
    from gaitspec import load_spec

    raw = load_spec(Path(__file__).resolve().parents[1] / "specs" / "trot.yaml").model_dump()
    raw["cpg"]["amplitude_std"] = 0.1
    with pytest.raises(ValueError, match=r"cpg.amplitude_std \(0.1\) lies below policy.low.min_std \(0.2\)"):
        GaitSpec.model_validate(raw)
    with pytest.raises(ValueError, match="cpg.amplitude_std: an end_to_end controller"):
        GaitSpec.model_validate({"name": "x", "controller": "end_to_end", "cpg": {"amplitude_std": 0.3}})
    with pytest.raises(ValueError, match="policy.low_observes_command: an end_to_end controller"):
        GaitSpec.model_validate({"name": "x", "controller": "end_to_end", "policy": {"low_observes_command": True}})


def test_per_action_init_std_fixes_each_outputs_std_and_its_log_prob():
    # a fixed per-action std: log N(a; mu, diag(s^2)) by hand in float64
    ac = ActorCritic(OBS, ACT, [8], [8], init_std=[0.3, 2.0], learn_std=False)
    obs, actions = torch.randn(5, OBS), torch.randn(5, ACT)
    mean = ac.actor(obs).double()
    s = torch.tensor([0.3, 2.0], dtype=torch.float64)
    expected = (-0.5 * ((actions.double() - mean) / s) ** 2 - s.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
    log_prob = ac.evaluate(obs, actions)[0]
    torch.testing.assert_close(log_prob.double(), expected, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="init_std has 3 values, the actor has 2 actions"):
        ActorCritic(OBS, ACT, [8], [8], init_std=[0.3, 2.0, 1.0])
    with pytest.raises(ValueError, match=r"min_std must lie in \[0, init_std=0.3\]"):
        ActorCritic(OBS, ACT, [8], [8], init_std=[0.3, 2.0], min_std=0.5)
