"""Random CPG periods for a share of the worlds while training (``train.random_period``).

Where the CPG policy settles on one period early, the low level learns to walk at that period only (a
period held at any other leaves it far slower: results/experiments.md). In the first ``round(fraction · N)``
worlds the period the env gets is drawn uniformly from ``period`` (``draw: command``: it follows the
command linearly, with a jitter, since the low level sees no command) and held for ``hold`` seconds, so the
low level meets every period; the CPG policy's samples from those worlds are masked out of its update.
After ``until`` of the budget every world takes the CPG policy's period again. On the device, without
host syncs (the rollout graph replays it); the draws come from the CPG learner's generator.
"""

from __future__ import annotations

import torch
from torch import Tensor

from gaitspec import GaitSpec


def command_period(command: Tensor, period: tuple[float, float], velocity: tuple[float, float]) -> Tensor:
    """The centre of ``draw: command``: the period range's top at the slowest command, its bottom at the
    fastest, linear between (commands outside the range clamped to it)."""
    (lo, hi), (v_lo, v_hi) = period, velocity
    x = ((command - v_lo) / (v_hi - v_lo)).clamp(0.0, 1.0)
    return hi - (hi - lo) * x


class RandomPeriod:
    """``fixed``: every world on that period for the whole run (the CPG policy learns nothing): the low
    level alone under a fixed period, as rsl_rl's VecEnv adapter trains it (tools/compare_rsl_rl.py)."""

    def __init__(
        self,
        spec: GaitSpec,
        num_envs: int,
        generator: torch.Generator,
        device: torch.device | str,
        fixed: float | None = None,
    ):
        cfg = spec.train.random_period
        self.lo, self.hi = (fixed, fixed) if fixed is not None else (cfg.period or spec.cpg.period)
        window = spec.timing.cpg_decimation * spec.timing.control_dt
        self.hold = max(1, round(cfg.hold / window))  # CPG windows between draws
        # iterations during which the worlds draw
        self.until = float("inf") if fixed is not None else cfg.until * spec.train.iterations
        self.generator = generator
        self.follow = fixed is None and cfg.draw == "command"  # the period follows the command
        self.jitter = cfg.jitter
        self.v_lo, self.v_hi = spec.command.velocity
        fraction = 1.0 if fixed is not None else cfg.fraction
        self.worlds = torch.arange(num_envs, device=device) < round(fraction * num_envs)
        self.mask = self.worlds.clone()  # the worlds drawing in this iteration (in place: a graph reads it)
        self.held = torch.zeros(num_envs, 1, device=device)
        self.windows = torch.zeros((), dtype=torch.long, device=device)  # CPG windows so far

    def start_iteration(self, iteration: int) -> None:
        """Before a rollout: draw in this iteration or not (a host decision, written in place)."""
        self.mask.copy_(self.worlds & (iteration < self.until))

    def apply(self, period: Tensor, command: Tensor) -> Tensor:
        """The CPG policy's periods [N, 1] with the drawing worlds' replaced by their draw (commands [N])."""
        u = torch.rand(self.held.shape, generator=self.generator, device=period.device)
        self.held.copy_(torch.where(self.windows % self.hold == 0, u, self.held))  # held uniform draws in [0, 1)
        self.windows += 1
        span = self.hi - self.lo
        if self.follow:  # the line command_period draws around, +- jitter / 2
            centre = command_period(command[:, None], (self.lo, self.hi), (self.v_lo, self.v_hi))
            drawn = (centre + span * self.jitter * (self.held - 0.5)).clamp(self.lo, self.hi)
        else:
            drawn = self.lo + span * self.held
        return torch.where(self.mask[:, None], drawn, period)

    def state_dict(self) -> dict:
        return {"held": self.held.cpu(), "windows": int(self.windows)}

    def load_state_dict(self, state: dict) -> None:
        if state["held"].shape == self.held.shape:
            self.held.copy_(state["held"])
            self.windows.fill_(state["windows"])
        else:  # another env count: draw afresh at the next window
            self.windows.zero_()
