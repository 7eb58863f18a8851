"""The spec's ``policy:``, ``ppo:`` and ``train:`` sections: networks, the PPO update and the training budget."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AfterValidator, Field, model_validator

from gaitspec.fields import MAX_ENVS, Interval, NonNegative, Positive, UnitOpen, finite
from gaitspec.strict import Strict


class PolicyNet(Strict):
    hidden: list[Annotated[int, Field(ge=1, le=4096)]] = Field(min_length=1)
    activation: Literal["leaky_relu", "elu", "relu", "tanh"] = "leaky_relu"
    init_std: Positive = 1.0
    min_std: NonNegative = 0.0
    initial_min_std: NonNegative | None = Field(
        None,
        description="the std's floor at the first iteration, held until `min_std_from` of the training budget and "
        "moved linearly to `min_std` by `min_std_until` (our design: explore widely while the policy chooses, then "
        "narrow the noise so that its mean settles where the reward is best, not where the noisy reward is); "
        "None: `min_std` throughout",
    )
    min_std_from: Annotated[float, Field(ge=0.0, lt=1.0)] = Field(
        0.0, description="share of the training budget's iterations at which the floor starts to move"
    )
    min_std_until: Annotated[float, Field(gt=0.0, le=1.0)] = Field(
        1.0, description="share of the training budget's iterations by which the floor has moved to `min_std`"
    )
    learn_std: bool = True
    noise_hold: Annotated[int, Field(ge=1, le=100000)] = Field(
        1, description="policy steps one draw of exploration noise is kept (1: fresh every step, the paper's)"
    )
    std_type: Literal["softplus", "scalar"] = Field(
        "softplus",
        description="a learned std's parameter: 'softplus': std = min_std + softplus(raw); 'scalar': std = "
        "max(raw, min_std), the parameter itself clamped at the floor (rsl_rl's 'scalar' std)",
    )
    init: Literal["orthogonal", "torch"] = Field(
        "orthogonal",
        description="actor and critic weights: 'orthogonal' (gain sqrt 2 hidden, 0.01 actor output, 1 critic "
        "output; zero biases) or 'torch' (PyTorch's default nn.Linear initialisation, rsl_rl's)",
    )

    monotone: Literal["none", "decreasing", "increasing"] = Field(
        "none",
        description="the actor's mean as a monotone function of its inputs (weights |W|, monotone activations): "
        "'decreasing' on the CPG policy, whose one input is the command, means a faster command never gets a "
        "longer period; only the CPG policy may take it (the low level's inputs are the robot's state)",
    )

    @model_validator(mode="after")
    def _std_bounds(self) -> PolicyNet:
        if self.min_std > self.init_std:
            raise ValueError(f"min_std {self.min_std} exceeds init_std {self.init_std}")
        if self.initial_min_std is not None:
            if not self.learn_std:
                raise ValueError("initial_min_std: a fixed std (learn_std: false) has no floor to move")
            if self.initial_min_std > self.init_std:
                raise ValueError(f"initial_min_std {self.initial_min_std} exceeds init_std {self.init_std}")
        elif (self.min_std_from, self.min_std_until) != (0.0, 1.0):
            raise ValueError("min_std_from and min_std_until schedule a floor that moves: set initial_min_std")
        if self.min_std_from >= self.min_std_until:
            raise ValueError(f"min_std_from {self.min_std_from} must come before min_std_until {self.min_std_until}")
        return self

    def min_std_at(self, iteration: int, iterations: int) -> float:
        """The std's floor during ``iteration`` (0-based) of a budget of ``iterations``."""
        if self.initial_min_std is None:
            return self.min_std
        start, end = self.min_std_from * iterations, self.min_std_until * iterations
        progress = min(1.0, max(0.0, iteration - start) / max(1.0, end - start))
        return self.initial_min_std + (self.min_std - self.initial_min_std) * progress


class Policy(Strict):
    low: PolicyNet = PolicyNet(hidden=[128, 128], init_std=1.0, min_std=0.2)
    high: PolicyNet = PolicyNet(hidden=[128], init_std=0.1, learn_std=False)
    critic_hidden: list[Annotated[int, Field(ge=1, le=4096)]] | None = Field(
        None, description="critic MLP; None = same as the actor's"
    )
    low_observes_command: bool = Field(
        False,
        description="the hierarchical low level also observes the command velocity (after its CPG part), so it can "
        "fit its stride to the command at any CPG period; the paper's low level sees the robot and the CPG only",
    )

    @model_validator(mode="after")
    def _low_not_monotone(self) -> Policy:
        if self.low.monotone != "none":
            raise ValueError(
                f"low.monotone must be 'none', not {self.low.monotone!r}: only the CPG policy (policy.high), whose "
                "one input is the command, maps it monotonically"
            )
        return self


class Ppo(Strict):
    learning_rate: Positive = 5e-4
    schedule: Literal["fixed", "adaptive"] = "fixed"
    desired_kl: Positive = 0.01
    epochs: Annotated[int, Field(ge=1, le=100)] = 4
    minibatches: Annotated[int, Field(ge=1, le=4096)] = 4
    gamma: UnitOpen = 0.996
    lam: Annotated[float, AfterValidator(finite), Field(ge=0, le=1)] = 0.95
    clip: Positive = 0.2
    value_coef: NonNegative = 0.5
    entropy_coef: NonNegative = 0.0
    max_grad_norm: Positive = 0.5
    clipped_value_loss: bool = True
    obs_clip: Positive = 5.0
    bounds_loss_coef: NonNegative = Field(
        0.0,
        description="weight of sum((mu - clamp(mu, lo, hi))^2) in the loss of a learner whose actions the env "
        "clamps to [lo, hi]: the CPG policy (its period, to cpg.period; the low level's actions are not "
        "clamped, so there it does nothing). Outside the range every sample is clamped to the same action, "
        "the surrogate has no gradient there, and a mean that drifted out stays out (rl_games' bounds loss)",
    )
    normalizer_update: Literal["act", "update"] = Field(
        "act",
        description="when the observation normaliser takes in new observations: 'act': before every action, "
        "'update': the whole rollout's after each update, so that a rollout is normalised by one set of "
        "statistics (rsl_rl's)",
    )
    grad_clip: Literal["global", "per_network"] = Field(
        "global",
        description="max_grad_norm over all parameters at once, or over the actor (with its std) and the critic "
        "separately (rsl_rl's)",
    )
    shuffle: Literal["epoch", "once"] = Field(
        "epoch", description="minibatch order: a new permutation every epoch, or one per update (rsl_rl's)"
    )
    advantage_norm: Literal["minibatch", "rollout"] = Field(
        "minibatch",
        description="advantages normalised to zero mean and unit std over each minibatch or over the whole "
        "rollout once (rsl_rl's default)",
    )


class RandomPeriod(Strict):
    """Worlds whose CPG period is drawn at random instead of chosen by the CPG policy: the low level
    learns to walk at every period, not only at the one the CPG policy settles on early. Their CPG-policy
    samples are left out of its update (the period it chose had no effect there)."""

    fraction: Annotated[float, Field(ge=0.0, le=1.0)] = Field(0.0, description="share of the worlds (0: off)")
    until: Annotated[float, Field(gt=0.0, le=1.0)] = Field(
        1.0, description="share of the training budget's iterations during which they draw"
    )
    hold: Positive = Field(1.0, description="seconds between draws (whole CPG windows)")
    period: Interval | None = Field(None, description="range the periods are drawn from, s (default: cpg.period)")
    draw: Literal["uniform", "command"] = Field(
        "uniform",
        description="uniform: T ~ U(period); command: T falls linearly from the range's top at the slowest command "
        "to its bottom at the fastest, ± jitter (the low level does not see the command: only a period that "
        "follows it tells the low level how fast to go)",
    )
    jitter: Annotated[float, Field(ge=0.0, le=1.0)] = Field(
        0.1, description="draw 'command': a uniform offset of ± jitter / 2 of the period range, redrawn every hold"
    )

    @model_validator(mode="after")
    def _learns_at_all(self) -> RandomPeriod:
        if self.fraction == 1.0 and self.until == 1.0:
            raise ValueError("fraction 1 until the end leaves the CPG policy no sample to learn from")
        return self


class Train(Strict):
    num_envs: Annotated[int, Field(ge=1, le=MAX_ENVS)] = 4096
    iterations: Annotated[int, Field(ge=1)] = 1500
    rollout_steps: Annotated[int, Field(ge=1, le=100000)] = Field(
        50, description="low-level steps per env per iteration (a multiple of the CPG decimation)"
    )
    checkpoint_every: Annotated[int, Field(ge=1)] = 100
    random_period: RandomPeriod = RandomPeriod()
    matmul_precision: Literal["highest", "high"] = Field(
        "highest",
        description="the policies' and their updates' float32 matmuls: highest (float32) or high (TF32 tensor cores "
        "on an NVIDIA GPU, about 3 significant digits in the inputs; on the CPU the same as highest)",
    )
