"""Preallocated rollout storage [num_steps, num_envs, ...] with GAE and a seeded minibatch generator.

A ``valid`` mask (1 = used in the PPO batch) comes with every step: the env marks samples of worlds that
diverged numerically as invalid. ``compute_returns`` also marks invalid any sample holding a non-finite
number (and counts it in ``nonfinite``) and overwrites it, so that no NaN reaches GAE or the PPO batch;
``add`` is plain copies (it runs every env step).
An invalid step ends its env's trajectory for GAE: its advantage is 0 and the step before it bootstraps
from V(s_t) (see ``compute_returns``). ``add`` and ``compute_returns`` never synchronise with the host.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import NamedTuple

import torch
from torch import Tensor


def gae(
    rewards: Tensor,
    values: Tensor,
    dones: Tensor,
    timeouts: Tensor,
    last_values: Tensor,
    gamma: float,
    lam: float,
) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimation with bootstrapped timeouts. Inputs [T, N] (last_values [N]).

    A timeout is an episode end that is not a failure: its reward gets + gamma * V(s_t) (rsl_rl's
    approximation of the value of the lost final state), and like any done it cuts the recursion.
        r'_t     = r_t + gamma * V_t * timeout_t
        delta_t  = r'_t + gamma * (1 - end_t) * V_{t+1} - V_t        (V_T = last_values)
        A_t      = delta_t + gamma * lam * (1 - end_t) * A_{t+1}
        R_t      = A_t + V_t,     end_t = max(done_t, timeout_t)
    Returns (advantages, returns).
    """
    rewards = rewards + gamma * values * timeouts
    not_end = 1.0 - torch.maximum(dones, timeouts)
    advantages = torch.empty_like(values)
    next_advantage = torch.zeros_like(last_values)
    next_value = last_values
    for t in reversed(range(values.shape[0])):
        delta = rewards[t] + gamma * not_end[t] * next_value - values[t]
        next_advantage = delta + gamma * lam * not_end[t] * next_advantage
        advantages[t] = next_advantage
        next_value = values[t]
    return advantages, advantages + values


class Batch(NamedTuple):
    obs: Tensor  # [B, obs_dim] (normalised, as the policy saw it)
    actions: Tensor  # [B, action_dim]
    values: Tensor  # [B] V_old(s)
    advantages: Tensor  # [B]
    returns: Tensor  # [B]
    log_probs: Tensor  # [B] log pi_old(a|s)
    mus: Tensor  # [B, action_dim] mean of pi_old
    sigmas: Tensor  # [B, action_dim] std of pi_old
    valid: Tensor  # [B] float mask, 1 = counts in the loss


class RolloutStorage:
    def __init__(self, num_envs: int, num_steps: int, obs_dim: int, action_dim: int, device: torch.device | str):
        self.num_envs, self.num_steps = num_envs, num_steps
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.device = torch.device(device)
        T, N = num_steps, num_envs

        def z(*shape: int) -> Tensor:
            return torch.zeros(T, N, *shape, device=self.device)

        self.obs = z(obs_dim)
        self.actions = z(action_dim)
        self.mus = z(action_dim)
        self.sigmas = z(action_dim)
        self.rewards, self.dones, self.timeouts, self.valid = z(), z(), z(), z()
        self.values, self.log_probs = z(), z()
        self.advantages, self.returns = z(), z()
        self.nonfinite = torch.zeros((), dtype=torch.long, device=self.device)  # samples auto-invalidated
        self.step = 0
        self.returns_ready = False  # compute_returns() ran on the current rollout

    def clear(self) -> None:
        self.step = 0
        self.returns_ready = False
        self.nonfinite.zero_()

    def mark_written(self) -> None:
        """A replayed CUDA graph of the rollout wrote every step and the returns (see Runner): set the
        host-side counters as ``add`` and ``compute_returns`` would have."""
        self.step = self.num_steps
        self.returns_ready = True

    @property
    def full(self) -> bool:
        return self.step == self.num_steps

    def add(
        self,
        obs: Tensor,
        actions: Tensor,
        log_probs: Tensor,
        values: Tensor,
        mus: Tensor,
        sigmas: Tensor,
        rewards: Tensor,
        dones: Tensor,
        timeouts: Tensor | None = None,
        valid: Tensor | None = None,
    ) -> None:
        """Copy one env step in place. Per-env vectors may be [N] or [N, 1], of any dtype (bool, int, float)."""
        if self.step >= self.num_steps:
            raise RuntimeError(f"rollout storage is full ({self.num_steps} steps); call clear() first")
        N, t = self.num_envs, self.step
        self.obs[t].copy_(obs)
        self.actions[t].copy_(actions)
        self.log_probs[t].copy_(log_probs.reshape(N))
        self.values[t].copy_(values.reshape(N))
        self.mus[t].copy_(mus)
        self.sigmas[t].copy_(sigmas)
        self.rewards[t].copy_(rewards.reshape(N))
        self.dones[t].copy_(dones.reshape(N))
        if timeouts is None:
            self.timeouts[t].zero_()
        else:
            self.timeouts[t].copy_(timeouts.reshape(N))
        if valid is None:
            self.valid[t].fill_(1.0)
        else:
            self.valid[t].copy_(valid.reshape(N) > 0)
        self.step += 1
        self.returns_ready = False

    @torch.no_grad()
    def _sanitize(self) -> None:
        """Mark invalid every sample holding a non-finite number (counted in ``nonfinite``) and overwrite the
        non-finite numbers of invalid samples, so that nothing non-finite reaches GAE or the PPO batch."""
        row = lambda x: torch.isfinite(x).all(-1)  # noqa: E731
        finite = row(self.obs) & row(self.actions) & row(self.mus) & row(self.sigmas)
        finite &= torch.isfinite(self.log_probs) & torch.isfinite(self.rewards)
        finite &= torch.isfinite(self.values)
        marked = self.valid > 0
        self.nonfinite.copy_((marked & ~finite).sum())
        bad = ~(marked & finite)
        self.valid.masked_fill_(bad, 0.0)
        for x, fill in ((self.obs, 0.0), (self.actions, 0.0), (self.mus, 0.0), (self.sigmas, 1.0)):
            x.masked_fill_(bad.unsqueeze(-1), fill)
        self.log_probs.masked_fill_(bad, 0.0)
        self.rewards.masked_fill_(bad, 0.0)
        # V(s_t) is kept whenever finite: the step before an invalid one bootstraps from it.
        self.values.nan_to_num_(nan=0.0, posinf=0.0, neginf=0.0)

    @torch.no_grad()
    def compute_returns(self, last_values: Tensor, gamma: float, lam: float) -> None:
        """Sanitise, then GAE over the stored rollout. An invalid step t is treated as a trajectory end with
        reward V_t: its delta and advantage are 0, and step t-1 bootstraps from V_t (truncation at the fault)."""
        if not self.full:
            raise RuntimeError(f"compute_returns() needs a full rollout: {self.step}/{self.num_steps} steps")
        self._sanitize()
        valid = self.valid > 0
        last_values = last_values.reshape(self.num_envs)
        last_values = torch.where(torch.isfinite(last_values), last_values, 0.0)
        rewards = torch.where(valid, self.rewards, self.values)
        dones = torch.where(valid, self.dones, 1.0)
        timeouts = torch.where(valid, self.timeouts, 0.0)
        advantages, returns = gae(rewards, self.values, dones, timeouts, last_values, gamma, lam)
        self.advantages.copy_(advantages)
        self.returns.copy_(returns)
        self.returns_ready = True

    def mini_batch_generator(
        self, num_minibatches: int, num_epochs: int, generator: torch.Generator, reshuffle: bool = True
    ) -> Iterator[Batch]:
        """Per epoch, one random permutation (drawn from ``generator``) of all num_steps * num_envs samples,
        split into ``num_minibatches`` minibatches whose sizes differ by at most one: every sample once.
        ``reshuffle=False``: one permutation for all epochs (the same minibatches each epoch, rsl_rl's)."""
        total = self.num_steps * self.num_envs
        if not 1 <= num_minibatches <= total:
            raise ValueError(f"cannot split {total} samples into {num_minibatches} minibatches")
        flat = Batch(
            obs=self.obs.reshape(total, self.obs_dim),
            actions=self.actions.reshape(total, self.action_dim),
            values=self.values.reshape(total),
            advantages=self.advantages.reshape(total),
            returns=self.returns.reshape(total),
            log_probs=self.log_probs.reshape(total),
            mus=self.mus.reshape(total, self.action_dim),
            sigmas=self.sigmas.reshape(total, self.action_dim),
            valid=self.valid.reshape(total),
        )
        perm = None
        for _ in range(num_epochs):
            if perm is None or reshuffle:
                perm = torch.randperm(total, generator=generator, device=generator.device).to(self.device)
            for idx in torch.tensor_split(perm, num_minibatches):
                yield Batch(*(x[idx] for x in flat))
