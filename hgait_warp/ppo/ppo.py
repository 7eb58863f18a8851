"""PPO (rsl_rl's algorithm, CleanRL's clarity) with a valid-sample mask and a NaN guard.

Rollout (hot loop, no host syncs):   actions = ppo.act(obs); env.step(actions); ppo.process_env_step(...)
Then:                                ppo.compute_returns(last_obs); stats = ppo.update()

update() synchronises with the host once, at the end (the NaN guard's check and the step counts): the
skip-this-step decision of the NaN guard and the adaptive learning rate are taken on the device, so the
epochs x minibatches of steps can be one CUDA graph (``cuda_graph``). The statistics it returns are 0-dim
device tensors, except ``lr``, ``skipped_steps`` and ``nan_restored`` which are already on the host.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import NamedTuple

import torch
from torch import Tensor

from hgait_warp.cuda_graph import Graphed, capture

from .distributed import all_reduce_grads, is_distributed, union_batch_stats
from .modules import ActorCritic
from .normalizer import EmpiricalNormalization
from .storage import RolloutStorage, gae

__all__ = [
    "PPO",
    "gae",
    "ppo_loss",
    "bounds_loss",
    "gaussian_kl",
    "adaptive_lr",
    "masked_mean",
    "all_reduce_grads",
    "union_batch_stats",
]

LR_MIN, LR_MAX = 1e-5, 1e-2

GradReducer = Callable[[Iterable[Tensor]], None]


# --------------------------------------------------------------------------- the equations
def masked_mean(x: Tensor, weights: Tensor | None = None) -> Tensor:
    """sum(w x) / sum(w) (plain mean without weights); masked entries may hold anything, even NaN."""
    if weights is None:
        return x.mean()
    return torch.where(weights > 0, x * weights, 0.0).sum() / weights.sum().clamp_min(1e-8)


def masked_mean_std(x: Tensor, weights: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """The weighted mean and unbiased std (like torch.std) of x; ``weights`` as in ``masked_mean``."""
    n = torch.ones_like(x).sum() if weights is None else weights.sum()
    mean = masked_mean(x, weights)
    return mean, (masked_mean((x - mean) ** 2, weights) * n / (n - 1).clamp_min(1.0)).sqrt()


def ppo_loss(
    log_prob: Tensor,
    old_log_prob: Tensor,
    advantages: Tensor,
    values: Tensor,
    old_values: Tensor,
    returns: Tensor,
    entropy: Tensor,
    *,
    clip: float,
    value_coef: float,
    entropy_coef: float,
    clipped_value_loss: bool = True,
    normalize_advantages: bool = True,
    weights: Tensor | None = None,
    advantage_stats: tuple[Tensor, Tensor] | None = None,
) -> dict[str, Tensor]:
    """The clipped PPO objective on one minibatch (all inputs [B]); means are weighted by ``weights``.

    loss = surrogate + value_coef * value - entropy_coef * entropy   (rsl_rl: no 1/2 on the value loss)
    ``advantage_stats`` (mean, std) replaces the minibatch's own for the normalisation (multi-GPU: the
    statistics of the union of all ranks' minibatches).
    """
    w = weights
    if normalize_advantages:  # per minibatch, over the valid samples (unbiased std, like torch.std)
        mean, std = masked_mean_std(advantages, w) if advantage_stats is None else advantage_stats
        advantages = (advantages - mean) / (std + 1e-8)

    ratio = torch.exp(log_prob - old_log_prob)
    surrogate = -torch.min(ratio * advantages, torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantages)

    if clipped_value_loss:
        values_clipped = old_values + torch.clamp(values - old_values, -clip, clip)
        value = torch.max((values - returns) ** 2, (values_clipped - returns) ** 2)
    else:
        value = (values - returns) ** 2

    surrogate, value, entropy = masked_mean(surrogate, w), masked_mean(value, w), masked_mean(entropy, w)
    clip_fraction = masked_mean(((ratio - 1.0).abs() > clip).float(), w)
    loss = surrogate + value_coef * value - entropy_coef * entropy
    return {"loss": loss, "surrogate": surrogate, "value": value, "entropy": entropy, "clip_fraction": clip_fraction}


def bounds_loss(mean: Tensor, low: Tensor, high: Tensor, weights: Tensor | None = None) -> Tensor:
    """How far the action means lie outside [low, high]: the weighted mean over the batch of
    sum_i (mean_i - clamp(mean_i, low_i, high_i))^2. Zero inside the range."""
    return masked_mean((mean - torch.maximum(torch.minimum(mean, high), low)).square().sum(-1), weights)


def gaussian_kl(mu_old: Tensor, sigma_old: Tensor, mu: Tensor, sigma: Tensor) -> Tensor:
    """KL(N_old || N_new) per sample, summed over the action dimension."""
    return (torch.log(sigma / sigma_old) + (sigma_old**2 + (mu_old - mu) ** 2) / (2.0 * sigma**2) - 0.5).sum(-1)


def adaptive_lr(lr: Tensor, kl: Tensor, desired_kl: float, lr_min: float = LR_MIN, lr_max: float = LR_MAX) -> Tensor:
    """rsl_rl's schedule: KL > 2 desired -> lr / 1.5; 0 < KL < desired / 2 -> lr * 1.5; within [lr_min, lr_max].
    On the device (no host sync); a non-finite KL leaves lr as it is."""
    lower = (lr / 1.5).clamp_min(lr_min)
    higher = (lr * 1.5).clamp_max(lr_max)
    new = torch.where(kl > 2.0 * desired_kl, lower, torch.where((kl > 0.0) & (kl < desired_kl / 2.0), higher, lr))
    return torch.where(torch.isfinite(kl), new, lr)


# --------------------------------------------------------------------------- the learner
class PendingUpdate(NamedTuple):
    """An update launched on the device (PPO.launch_update) and not yet checked."""

    state: list[Tensor]  # what the update changes in place
    saved: list[Tensor]  # their values before it, for the NaN guard
    sums: dict[str, Tensor]  # the logged terms summed over the steps taken
    steps: Tensor  # how many steps were taken


class PPO:
    """One PPO learner: an ActorCritic, its optional observation normaliser, rollout storage and optimiser.

    ``cfg`` is a gaitspec ``Ppo`` model. ``obs_normalizer=None`` means no normalisation (use
    ``PPO.from_spec`` for the spec's running normaliser clipped at ``cfg.obs_clip``). ``grad_reducer`` is
    called with the parameters after backward and before clipping (multi-GPU: ``all_reduce_grads``).
    ``seed`` seeds the learner's own generator (action noise and minibatch order), which is saved in
    ``state_dict`` so that a resumed run continues exactly. ``noise_hold`` > 1 keeps one draw of the
    exploration noise for that many ``act`` calls: for an action whose effect builds up over many steps
    (the CPG period sets the speed over a stride, not in one 0.05 s window), white noise may average
    out before the return can tell which way was better. ``action_bounds`` (low, high): the range the
    env clamps the actions to; with ``cfg.bounds_loss_coef`` > 0 the loss keeps the means inside it.
    ``cuda_graph`` (one GPU): the update's steps run as one CUDA graph from the second update on.
    ``compile_act`` / ``compile_loss``: act's normalisation, MLPs and sample, or the minibatch's forward pass,
    KL and PPO loss, run as ``torch.compile``d functions (fused kernels; the same math to float rounding).
    """

    def __init__(
        self,
        actor_critic: ActorCritic,
        cfg,  # gaitspec.learning.Ppo
        num_envs: int,
        num_steps: int,
        obs_dim: int,
        action_dim: int,
        device: torch.device | str,
        obs_normalizer: EmpiricalNormalization | None = None,
        grad_reducer: GradReducer | None = None,
        seed: int = 0,
        noise_hold: int = 1,
        action_bounds: tuple[Sequence[float], Sequence[float]] | None = None,
        cuda_graph: bool = False,
        compile_act: bool = False,
        compile_loss: bool = False,
    ):
        if noise_hold < 1:
            raise ValueError(f"noise_hold must be >= 1, got {noise_hold}")
        self.cfg = cfg
        self.device = torch.device(device)
        self.actor_critic = actor_critic.to(self.device)
        self.obs_normalizer = obs_normalizer.to(self.device) if obs_normalizer is not None else None
        self.grad_reducer = grad_reducer
        # A tensor, which the adaptive schedule updates in place on the device. Fused Adam (one kernel for
        # all parameters) reads it there, and skips a step where ``found_inf`` is set (its AMP hook): the
        # NaN guard's skip needs no host sync either.
        self.lr = torch.tensor(float(cfg.learning_rate), device=self.device)
        self.optimizer = torch.optim.Adam(self.actor_critic.parameters(), lr=self.lr, fused=True)
        self.optimizer.found_inf = torch.zeros((), device=self.device)
        self._init_optimizer_state()
        self.storage = RolloutStorage(num_envs, num_steps, obs_dim, action_dim, self.device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.nan_restores = 0  # updates undone by the NaN guard, over the learner's life
        self.skipped_steps = 0  # optimiser steps skipped for a non-finite loss or gradient, over its life
        self._pending: tuple[Tensor, ...] | None = None
        self.noise_hold = noise_hold
        self._noise = torch.zeros(num_envs, action_dim, device=self.device)  # the held draw
        # act() calls so far (a new draw every noise_hold of them), on the device so that a captured
        # rollout graph decides the redraw on each replay
        self._acts = torch.zeros((), dtype=torch.long, device=self.device)
        self.action_bounds = None  # (low, high) [action_dim] where the env clamps the actions
        if action_bounds is not None:
            low, high = (
                torch.as_tensor(b, dtype=torch.float32, device=self.device).reshape(action_dim) for b in action_bounds
            )
            if not bool((low < high).all()):
                raise ValueError(f"action_bounds: every low must lie below its high, got {action_bounds}")
            self.action_bounds = (low, high)
        # The update's steps as one CUDA graph (one GPU only: the multi-GPU update all-reduces).
        self.cuda_graph = cuda_graph and self.device.type == "cuda" and grad_reducer is None
        self._optimise_graph = Graphed("the update", self._optimise, [self.generator], self._capture_optimise)
        fns = (self.actor_critic.evaluate, gaussian_kl, ppo_loss)
        self._compiled = tuple(torch.compile(fn, dynamic=False) for fn in fns) if compile_loss else None
        # the normaliser's update stays outside: torch 2.13's inductor drops writes to its 0-d float64 count
        self._compiled_act = torch.compile(self._act_core, dynamic=False) if compile_act else None

    @classmethod
    def from_spec(
        cls,
        net,  # gaitspec.learning.PolicyNet
        critic_hidden: Sequence[int] | None,
        cfg,  # gaitspec.learning.Ppo
        num_envs: int,
        num_steps: int,
        obs_dim: int,
        action_dim: int,
        device: torch.device | str,
        output_bias: Sequence[float] | Tensor | None = None,
        init_std: Sequence[float] | None = None,
        normalize_obs: bool = True,
        grad_reducer: GradReducer | None = None,
        seed: int = 0,
        action_bounds: tuple[Sequence[float], Sequence[float]] | None = None,
        cuda_graph: bool = False,
        compile_act: bool = False,
        compile_loss: bool = False,
    ) -> PPO:
        ac = ActorCritic.from_spec(net, critic_hidden, obs_dim, action_dim, output_bias=output_bias, init_std=init_std)
        normalizer = EmpiricalNormalization(obs_dim, clip=cfg.obs_clip) if normalize_obs else None
        return cls(
            ac,
            cfg,
            num_envs,
            num_steps,
            obs_dim,
            action_dim,
            device,
            normalizer,
            grad_reducer,
            seed,
            noise_hold=net.noise_hold,
            action_bounds=action_bounds,
            cuda_graph=cuda_graph,
            compile_act=compile_act,
            compile_loss=compile_loss,
        )

    # ------------------------------------------------------------------ rollout
    def normalize(self, obs: Tensor) -> Tensor:
        return self.obs_normalizer(obs) if self.obs_normalizer is not None else obs

    @torch.no_grad()
    def act(self, obs: Tensor) -> Tensor:
        """Update the normaliser with obs, sample actions, and hold the transition until process_env_step."""
        if self._pending is not None:
            raise RuntimeError("act() called twice without process_env_step()")
        if self.obs_normalizer is not None:
            self.obs_normalizer.update(obs, refresh=self.cfg.normalizer_update == "act")
        else:
            obs = obs.clone()  # the env may overwrite its observation buffer in place
        # the noise is drawn here, outside the core (torch.compile cannot trace a draw from a torch.Generator)
        fresh = torch.randn((obs.shape[0], self._noise.shape[1]), generator=self.generator, device=self.device)
        noise = fresh
        if self.noise_hold > 1:
            self._noise.copy_(torch.where(self._acts % self.noise_hold == 0, fresh, self._noise))
            self._acts += 1
            noise = self._noise
        self._pending = (self._compiled_act or self._act_core)(obs, noise)
        return self._pending[1].clone()  # the caller may clamp/modify it in place; the stored copy stays exact

    def _act_core(self, obs: Tensor, noise: Tensor) -> tuple[Tensor, ...]:
        """(normalised obs, actions, log_prob, value, mean, std) for obs and standard-normal noise."""
        obs = self.normalize(obs)
        return (obs, *self.actor_critic.act(obs, noise=noise))

    @torch.no_grad()
    def act_inference(self, obs: Tensor) -> Tensor:
        """Deterministic action (the mean); the normaliser is not updated."""
        return self.actor_critic.act_inference(self.normalize(obs))

    def process_env_step(
        self, rewards: Tensor, dones: Tensor, timeouts: Tensor | None = None, valid: Tensor | None = None
    ) -> None:
        """Store the pending transition with the env's reward, done, timeout and valid flags (all [N])."""
        if self._pending is None:
            raise RuntimeError("process_env_step() called without act()")
        obs, actions, log_prob, value, mean, std = self._pending
        self.storage.add(obs, actions, log_prob, value, mean, std, rewards, dones, timeouts, valid)
        self._pending = None

    @torch.no_grad()
    def compute_returns(self, last_obs: Tensor) -> None:
        last_values = self.actor_critic.value(self.normalize(last_obs))
        self.storage.compute_returns(last_values, self.cfg.gamma, self.cfg.lam)

    # ------------------------------------------------------------------ update
    def _init_optimizer_state(self) -> None:
        """Adam's state as its first step would create it (fused: the step count on the device), made now:
        update() snapshots and restores a fixed list of tensors in place."""
        for p in self.actor_critic.parameters():
            if p.requires_grad and not self.optimizer.state[p]:
                self.optimizer.state[p] = {
                    "step": torch.zeros((), dtype=torch.float32, device=self.device),
                    "exp_avg": torch.zeros_like(p),
                    "exp_avg_sq": torch.zeros_like(p),
                }

    def _update_state(self) -> list[Tensor]:
        """What an update changes, as tensors it changes in place: parameters, Adam's moments and step
        counts, the learning rate (in place, so that a captured update graph keeps its memory)."""
        tensors = list(self.actor_critic.state_dict().values())
        for state in self.optimizer.state.values():
            tensors += [v for v in state.values() if torch.is_tensor(v)]
        return tensors + [self.lr]

    def update(self) -> dict[str, Tensor | float | int | bool]:
        """Epochs x minibatches of clipped-PPO steps over the stored rollout, then clear the storage.
        A NaN guard: a step with a non-finite loss or gradient is skipped, and an update that leaves any
        parameter or optimiser state non-finite is undone."""
        return self.finish_update(self.launch_update())

    def launch_update(self) -> PendingUpdate:
        """update()'s device work, queued on the current stream without a host sync (the Runner queues the two
        learners' on two streams, so that they overlap); finish_update() completes it."""
        if not self.storage.full:
            raise RuntimeError(f"update() needs a full rollout: {self.storage.step}/{self.storage.num_steps} steps")
        if not self.storage.returns_ready:
            raise RuntimeError("update() needs compute_returns(last_obs) first")
        state = self._update_state()
        saved = [t.detach().clone() for t in state]  # the last good state
        sums, steps = self._optimise_graph() if self.cuda_graph else self._optimise()
        if self.obs_normalizer is not None and self.cfg.normalizer_update == "update":
            self.obs_normalizer.refresh()  # the rollout's observations, for the next rollout
        return PendingUpdate(state, saved, sums, steps)

    def finish_update(self, pending: PendingUpdate) -> dict[str, Tensor | float | int | bool]:
        """The NaN guard and the logged numbers of a launched update (its one host sync), then clear the storage."""
        state, saved, sums, steps = pending
        finite = torch.stack([torch.isfinite(t).all() for t in state]).all()
        all_finite, taken, lr = torch.stack([finite.to(self.lr.dtype), steps, self.lr]).tolist()  # the one sync
        nan_restored = not all_finite
        if nan_restored:
            with torch.no_grad():
                for t, good in zip(state, saved):
                    t.copy_(good)
            lr = float(saved[-1])
            self.nan_restores += 1
        skipped = self.cfg.epochs * self.cfg.minibatches - int(taken)
        self.skipped_steps += skipped

        stats: dict[str, Tensor | float | int | bool] = {k: v / max(taken, 1.0) for k, v in sums.items()}
        stats.update(
            std=self.actor_critic.std.detach().mean(),
            valid_fraction=self.storage.valid.mean(),
            nonfinite_samples=self.storage.nonfinite.clone(),
            lr=lr,
            skipped_steps=skipped,
            nan_restored=nan_restored,
        )
        self.storage.clear()
        return stats

    def _capture_optimise(self, fn, generators):
        for group in self.optimizer.param_groups:  # fused Adam: only the capture check reads the flag
            group["capturable"] = True
        return capture(fn, generators)

    def _optimise(self) -> tuple[dict[str, Tensor], Tensor]:
        """The PPO steps of one update, without a host sync (so that they can be one CUDA graph). Returns
        the sums of the logged terms over the steps taken, and how many were taken."""
        cfg, ac = self.cfg, self.actor_critic
        evaluate, kl_of, loss_of = self._compiled or (ac.evaluate, gaussian_kl, ppo_loss)
        params = [p for p in ac.parameters() if p.requires_grad]
        distributed = is_distributed()
        loss_keys = ("loss", "surrogate", "value", "entropy", "clip_fraction", "bounds")
        bounded = self.action_bounds is not None and cfg.bounds_loss_coef > 0
        zero = torch.zeros((), device=self.device)
        sum_keys = (*loss_keys, "kl", "grad_norm")
        totals = torch.zeros(len(sum_keys), device=self.device)  # one vector: three ops a step, not sixteen
        steps = torch.zeros((), device=self.device)
        rollout_stats = self._rollout_advantage_stats() if cfg.advantage_norm == "rollout" else None
        groups = [params] if cfg.grad_clip == "global" else self._network_params()
        batches = self.storage.mini_batch_generator(
            cfg.minibatches, cfg.epochs, self.generator, reshuffle=cfg.shuffle == "epoch"
        )
        for batch in batches:
            log_prob, entropy, value, mu, sigma = evaluate(batch.obs, batch.actions)
            advantage_stats, weight = rollout_stats, None
            with torch.no_grad():
                kl = kl_of(batch.mus, batch.sigmas, mu, sigma)
                if distributed:  # the union minibatch's KL and advantage statistics (see union_batch_stats)
                    kl, adv_mean, adv_std, weight = union_batch_stats(kl, batch.advantages, batch.valid)
                    advantage_stats = rollout_stats or (adv_mean, adv_std)
                else:
                    kl = masked_mean(kl, batch.valid)
            losses = loss_of(
                log_prob,
                batch.log_probs,
                batch.advantages,
                value,
                batch.values,
                batch.returns,
                entropy,
                clip=cfg.clip,
                value_coef=cfg.value_coef,
                entropy_coef=cfg.entropy_coef,
                clipped_value_loss=cfg.clipped_value_loss,
                weights=batch.valid,
                advantage_stats=advantage_stats,
            )
            if bounded:
                losses["bounds"] = bounds_loss(mu, *self.action_bounds, weights=batch.valid)
                losses["loss"] = losses["loss"] + cfg.bounds_loss_coef * losses["bounds"]
            else:
                losses["bounds"] = zero
            self.optimizer.zero_grad(set_to_none=False)
            (losses["loss"] if weight is None else losses["loss"] * weight).backward()
            with torch.no_grad():
                # A non-finite loss poisons a gradient (x * 0 is NaN for x = +-inf/NaN), so the skip decision
                # below, taken on the (reduced) gradient norm, is the same on every rank.
                next(p for p in params if p.grad is not None).grad.add_(losses["loss"].detach() * 0.0)
            if self.grad_reducer is not None:
                self.grad_reducer(params)
            # the norm before clipping: of all parameters (per network: the root of their squares' sum)
            norms = [torch.nn.utils.clip_grad_norm_(group, cfg.max_grad_norm) for group in groups]
            grad_norm = norms[0] if len(norms) == 1 else torch.stack(norms).square().sum().sqrt()
            with torch.no_grad():
                finite = torch.isfinite(grad_norm)
                if cfg.schedule == "adaptive":
                    self.lr.copy_(adaptive_lr(self.lr, kl, cfg.desired_kl))
                self.optimizer.found_inf.copy_(~finite)  # fused Adam skips the step where it is set
                self.optimizer.step()
                steps += finite
                logged = torch.stack([*(losses[k].detach() for k in loss_keys), kl, grad_norm])
                totals += torch.where(finite, logged, 0.0)
        self.optimizer.zero_grad(set_to_none=False)  # the gradients keep their memory (a graph holds it)
        return dict(zip(sum_keys, totals.unbind())), steps

    def _network_params(self) -> list[list[Tensor]]:
        """The actor's parameters (with a learned std) and the critic's: ``grad_clip`` 'per_network'."""
        ac = self.actor_critic
        critic = {id(p) for p in ac.critic.parameters()}
        actor = [p for p in ac.parameters() if p.requires_grad and id(p) not in critic]
        return [actor, [p for p in ac.critic.parameters() if p.requires_grad]]

    def _rollout_advantage_stats(self) -> tuple[Tensor, Tensor]:
        """(mean, unbiased std) of the stored advantages over the valid samples (of every rank's rollout
        under torch.distributed): ``advantage_norm`` 'rollout'."""
        adv, valid = self.storage.advantages.reshape(-1), self.storage.valid.reshape(-1)
        if is_distributed():
            _, mean, std, _ = union_batch_stats(torch.zeros_like(adv), adv, valid)
            return mean, std
        return masked_mean_std(adv, valid)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {
            "model": self.actor_critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "normalizer": self.obs_normalizer.state_dict() if self.obs_normalizer is not None else None,
            "lr": float(self.lr),
            **self.noise_state(),
            "nan_restores": self.nan_restores,
            "skipped_steps": self.skipped_steps,
        }

    def noise_state(self) -> dict:
        """Where the learner's randomness stands: its generator and the held noise draw (part of
        ``state_dict``; multi-GPU checkpoints keep one per rank)."""
        return {
            "generator": self.generator.get_state(),
            "noise": self._noise.to("cpu", copy=True),
            "acts": int(self._acts),
        }

    def load_noise_state(self, state: dict) -> None:
        if "generator" in state:
            self.generator.set_state(state["generator"])
        if "noise" in state and state["noise"].shape == self._noise.shape:
            self._noise.copy_(state["noise"])
            self._acts.fill_(int(state["acts"]))
        elif "noise" in state:  # resumed with another env count: every env draws afresh at its next act
            self._acts.zero_()

    def load_state_dict(self, state: dict) -> None:
        self.actor_critic.load_state_dict(state["model"])
        # Adam's state loads into the tensors it has (a captured update graph holds them), its step counts
        # as float32 on the parameters' device (fused Adam's); the saved groups replace ours, so the
        # device-side lr and the flags are set again.
        held = {p: dict(opt_state) for p, opt_state in self.optimizer.state.items()}
        capturable = self.optimizer.param_groups[0].get("capturable", False)
        self.optimizer.load_state_dict(state["optimizer"])
        for group in self.optimizer.param_groups:
            group.update(lr=self.lr, fused=True, capturable=capturable)
        for p, tensors in held.items():
            loaded = self.optimizer.state.get(p, {})  # none for a parameter never stepped
            for key, tensor in tensors.items():
                if key in loaded:
                    tensor.copy_(loaded[key])
                else:
                    tensor.zero_()
            self.optimizer.state[p] = tensors
        if self.obs_normalizer is not None:
            if state.get("normalizer") is None:
                raise ValueError("checkpoint has no observation normaliser but this learner uses one")
            self.obs_normalizer.load_state_dict(state["normalizer"])
        self.lr.fill_(float(state["lr"]))
        self.load_noise_state(state)
        self.nan_restores = int(state.get("nan_restores", 0))
        self.skipped_steps = int(state.get("skipped_steps", 0))
        self._pending = None
