"""Gaussian MLP actor and MLP critic (rsl_rl's ActorCritic, with a std that cannot go negative or NaN).

Shapes: observations [B, num_obs], actions/means/stds [B, num_actions], log-probs/values/entropies [B].
Pure torch and device-agnostic; ``act``/``evaluate`` never synchronise with the host.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import get_args

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from gaitspec.learning import PolicyNet

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "leaky_relu": nn.LeakyReLU,
    "elu": nn.ELU,
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
}

HIDDEN_GAIN = math.sqrt(2.0)
ACTOR_OUTPUT_GAIN = 0.01
CRITIC_OUTPUT_GAIN = 1.0
# Absolute floor of the std: with min_std = 0 and a very negative raw parameter, softplus underflows to 0 and
# log(std) would be -inf. The floor keeps every log-prob finite.
STD_FLOOR = 1e-6
LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


# the spec's choices (gaitspec.learning.PolicyNet), one list for both
INITS = get_args(PolicyNet.model_fields["init"].annotation)
STD_TYPES = get_args(PolicyNet.model_fields["std_type"].annotation)
MONOTONE = get_args(PolicyNet.model_fields["monotone"].annotation)
# A monotone net's first-layer hinges start spread over the normalised input's range, not all at 0
MONOTONE_KNOTS = 2.0


class MonotoneLinear(nn.Linear):
    """y = sign * x |W|^T + b: every output non-decreasing (sign 1) or non-increasing (sign -1) in every input.
    Stored like nn.Linear (the raw W), so the state dict and the exported file keep their shape."""

    def __init__(self, num_in: int, num_out: int, sign: float = 1.0):
        super().__init__(num_in, num_out)
        self.sign = float(sign)

    def forward(self, x: Tensor) -> Tensor:
        return F.linear(x, self.sign * self.weight.abs(), self.bias)


def mlp(
    num_in: int,
    hidden: Sequence[int],
    num_out: int,
    activation: str,
    output_gain: float,
    init: str = "orthogonal",
    monotone: str = "none",
) -> nn.Sequential:
    """Linear-activation stack. ``init`` 'orthogonal': gain sqrt(2) on hidden layers, ``output_gain`` on the
    last, zero biases; 'torch': nn.Linear's own initialisation (``output_gain`` unused). ``monotone``
    'increasing' / 'decreasing': every layer a ``MonotoneLinear`` (the activations are all non-decreasing), the
    last one's sign giving the direction; with 'orthogonal' the first layer's hinges start at -2..2."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"unknown activation {activation!r}; choose one of {sorted(ACTIVATIONS)}")
    if init not in INITS:
        raise ValueError(f"unknown init {init!r}; choose one of {list(INITS)}")
    if monotone not in MONOTONE:
        raise ValueError(f"unknown monotone {monotone!r}; choose one of {list(MONOTONE)}")
    ortho = init == "orthogonal"

    def linear(a: int, b: int, sign: float = 1.0) -> nn.Linear:
        return nn.Linear(a, b) if monotone == "none" else MonotoneLinear(a, b, sign)

    layers: list[nn.Module] = []
    sizes = [num_in, *hidden]
    for a, b in zip(sizes[:-1], sizes[1:]):
        layer = linear(a, b)
        layers += [_orthogonal(layer, HIDDEN_GAIN) if ortho else layer, ACTIVATIONS[activation]()]
    last = linear(sizes[-1], num_out, -1.0 if monotone == "decreasing" else 1.0)
    layers.append(_orthogonal(last, output_gain) if ortho else last)
    if monotone != "none" and ortho and hidden:
        _spread_hinges(layers[0])
    return nn.Sequential(*layers)


def _spread_hinges(layer: nn.Linear) -> None:
    # zero biases put every unit's hinge at input 0, so the net starts as two linear pieces; spread them instead
    with torch.no_grad():
        knots = torch.empty(layer.out_features).uniform_(-MONOTONE_KNOTS, MONOTONE_KNOTS)
        layer.bias.copy_(-layer.weight.abs().sum(1) * knots)


def _orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain=gain)
    nn.init.zeros_(layer.bias)
    return layer


def inverse_softplus(y: float) -> float:
    """x with softplus(x) = y, for y > 0 (stable for large y)."""
    return y + math.log(-math.expm1(-y))


def gaussian_log_prob(actions: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """log N(actions; mean, diag(std^2)), summed over the action dimension."""
    return (-0.5 * ((actions - mean) / std) ** 2 - std.log() - LOG_SQRT_2PI).sum(-1)


def gaussian_entropy(std: Tensor) -> Tensor:
    """Entropy of N(., diag(std^2)), summed over the action dimension: sum(0.5 + log(sqrt(2 pi)) + log std)."""
    return (0.5 + LOG_SQRT_2PI + std.log()).sum(-1)


class ActorCritic(nn.Module):
    """pi(a|s) = N(actor(s), diag(std^2)) with a state-independent std; V(s) = critic(s).

    ``std_type`` 'softplus': std = max(min_std + softplus(raw), STD_FLOOR); 'scalar' (rsl_rl's): std =
    max(raw, min_std, STD_FLOOR), whose gradient is the same as the std's above the floor and zero below it.
    raw is initialised so that std starts at ``init_std`` (one value, or one per action); with
    ``learn_std=False`` std is a fixed buffer equal to ``init_std``. ``init``: see ``mlp``.
    ``monotone``: the actor's mean monotone in the observations (see ``mlp``); the critic is never constrained.
    ``output_bias``: initial bias of the actor's output layer, one value per action (e.g. to start the
    CPG period at its initial value); with the 0.01 output gain the initial mean is ~ this bias.
    """

    def __init__(
        self,
        num_obs: int,
        num_actions: int,
        actor_hidden: Sequence[int],
        critic_hidden: Sequence[int],
        activation: str = "elu",
        init_std: float | Sequence[float] = 1.0,
        min_std: float = 0.0,
        learn_std: bool = True,
        output_bias: Sequence[float] | Tensor | None = None,
        std_type: str = "softplus",
        init: str = "orthogonal",
        monotone: str = "none",
    ):
        super().__init__()
        if std_type not in STD_TYPES:
            raise ValueError(f"unknown std_type {std_type!r}; choose one of {list(STD_TYPES)}")
        stds = [float(init_std)] * num_actions if isinstance(init_std, (int, float)) else [float(x) for x in init_std]
        if len(stds) != num_actions:
            raise ValueError(f"init_std has {len(stds)} values, the actor has {num_actions} actions")
        if not all(x > 0 and math.isfinite(x) for x in stds):
            raise ValueError(f"init_std must be positive finite numbers, got {init_std}")
        if not (0 <= min_std <= min(stds)):
            raise ValueError(f"min_std must lie in [0, init_std={min(stds)}], got {min_std}")
        self.num_obs, self.num_actions = num_obs, num_actions
        self.min_std, self.learn_std, self.std_type = float(min_std), bool(learn_std), std_type
        # the floor as a device tensor, so that set_min_std moves it under a captured CUDA graph too
        self.register_buffer("std_floor", torch.tensor(self._floor_value()), persistent=False)
        self.actor = mlp(num_obs, actor_hidden, num_actions, activation, ACTOR_OUTPUT_GAIN, init, monotone)
        self.critic = mlp(num_obs, critic_hidden, 1, activation, CRITIC_OUTPUT_GAIN, init)
        if output_bias is not None:
            bias = torch.as_tensor(output_bias, dtype=torch.float32).reshape(-1)
            if bias.numel() != num_actions:
                raise ValueError(f"output_bias has {bias.numel()} values, the actor has {num_actions} actions")
            with torch.no_grad():
                self.actor[-1].bias.copy_(bias)
        if learn_std and std_type == "scalar":
            self.std_param = nn.Parameter(torch.tensor(stds))
        elif learn_std:
            # init_std == min_std would need raw = -inf; start a hair above min_std instead.
            self.std_param = nn.Parameter(torch.tensor([inverse_softplus(max(x - min_std, 1e-6)) for x in stds]))
        else:
            self.register_buffer("std_fixed", torch.tensor(stds))

    @classmethod
    def from_spec(
        cls,
        net,  # gaitspec.learning.PolicyNet
        critic_hidden: Sequence[int] | None,
        num_obs: int,
        num_actions: int,
        output_bias: Sequence[float] | Tensor | None = None,
        init_std: Sequence[float] | None = None,
    ) -> ActorCritic:
        """Build from a spec's PolicyNet; ``critic_hidden=None`` means the actor's hidden sizes, ``init_std``
        (one per action) the PolicyNet's own."""
        return cls(
            num_obs,
            num_actions,
            actor_hidden=list(net.hidden),
            critic_hidden=list(critic_hidden) if critic_hidden is not None else list(net.hidden),
            activation=net.activation,
            init_std=net.init_std if init_std is None else init_std,
            min_std=net.min_std_at(0, 1),
            learn_std=net.learn_std,
            output_bias=output_bias,
            std_type=net.std_type,
            init=net.init,
            monotone=net.monotone,
        )

    def set_min_std(self, min_std: float) -> None:
        """Move a learned std's floor (a spec's ``initial_min_std`` schedule); in place, no host sync."""
        self.min_std = float(min_std)
        self.std_floor.fill_(self._floor_value())

    def _floor_value(self) -> float:
        # 'scalar' clamps at the floor, which STD_FLOOR bounds; 'softplus' adds min_std itself (0 allowed)
        return max(self.min_std, STD_FLOOR) if self.std_type == "scalar" else self.min_std

    @property
    def std(self) -> Tensor:
        """[num_actions], always >= max(min_std, STD_FLOOR) and finite for a finite raw parameter."""
        if self.learn_std and self.std_type == "scalar":
            return self.std_param.clamp_min(self.std_floor)
        if self.learn_std:
            return (self.std_floor + F.softplus(self.std_param)).clamp_min(STD_FLOOR)
        return self.std_fixed

    def act(self, obs: Tensor, generator: torch.Generator | None = None, noise: Tensor | None = None):
        """Sample a ~ pi(.|obs) (a = mean + std * noise, ``noise`` ~ N(0, 1) drawn here unless given).
        Returns (actions, log_prob, value, mean, std), std expanded to the mean's shape."""
        mean = self.actor(obs)
        per_action = self.std  # once: each read of the property dispatches its ops again
        std = per_action.expand_as(mean)
        if noise is None:
            noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        actions = torch.addcmul(mean, std, noise)  # mean + std * noise
        # = gaussian_log_prob(actions, mean, std), since (actions - mean) / std = noise; fewer kernels
        log_prob = -0.5 * noise.square().sum(-1) - (per_action.log() + LOG_SQRT_2PI).sum()
        return actions, log_prob, self.critic(obs).squeeze(-1), mean, std

    def act_inference(self, obs: Tensor) -> Tensor:
        """The deterministic action: the mean."""
        return self.actor(obs)

    def evaluate(self, obs: Tensor, actions: Tensor):
        """Returns (log_prob, entropy, value, mean, std) of the given actions under the current policy."""
        mean = self.actor(obs)
        std = self.std.expand_as(mean)
        return (
            gaussian_log_prob(actions, mean, std),
            gaussian_entropy(std),
            self.critic(obs).squeeze(-1),
            mean,
            std,
        )

    def value(self, obs: Tensor) -> Tensor:
        return self.critic(obs).squeeze(-1)

    def forward(self, obs: Tensor) -> Tensor:
        return self.act_inference(obs)
