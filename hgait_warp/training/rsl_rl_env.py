"""An rsl_rl ``VecEnv`` over ``GaitEnv``: train a spec's local feedback policy with rsl_rl's ``OnPolicyRunner``.

For an end-to-end spec (the paper's baseline) this is the whole controller. For a hierarchical spec the
adapter plays the CPG policy's part: the CPG period is held fixed (``period=0.5``) or scripted
(``period=f(command)``, a callable from the commanded velocities [N] to periods [N]), given to the
synchronizer every ``cpg_dt`` as hgait's runner gives the high level's output. rsl_rl then learns the
low level under that period.

What only hgait's own Runner does: the 20 Hz CPG learner (a second PPO at its own rate, rewarded with
the sum of its sub-steps' rewards), the valid-sample mask (a diverged world's sample is left out of
GAE and the PPO batch), the rollout and updates as CUDA graphs, multi-GPU over torch.distributed with
hgait's checkpoints. The cost curriculum runs here too, once per iteration (``attach_curriculum``).

Diverged worlds: GaitEnv zeroes a diverged world's reward and resets it; rsl_rl has no per-sample mask,
so the adapter reports it as a termination (done, not a timeout) with reward 0, and counts it in
``extras["log"]["/hgait/diverged_worlds"]`` (and ``diverged_total``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict

from gaitspec import GaitSpec
from hgait_warp.sim.env import GaitEnv

try:
    from rsl_rl.env import VecEnv
except ImportError as exc:  # an optional extra
    raise ImportError("hgait_warp.training.rsl_rl_env needs rsl-rl-lib: pip install 'hgait[rsl]'") from exc

Period = float | Callable[[torch.Tensor], torch.Tensor]


class GaitVecEnv(VecEnv):
    """``GaitEnv`` as an rsl_rl ``VecEnv``: one observation group, ``"policy"`` (the low level's observation).

    Every observation handed out is a fresh tensor (GaitEnv rewrites its buffers in place each step),
    as rsl_rl requires until the transition is stored. ``period``: the CPG period (s) of a hierarchical
    spec, fixed or a function of the command; must be None for an end-to-end spec.
    """

    def __init__(
        self,
        spec: GaitSpec,
        num_envs: int | None = None,
        device: str = "cpu",
        seed: int | None = None,
        period: Period | None = None,
    ):
        self.spec = spec
        self.env = GaitEnv(spec, num_envs or spec.train.num_envs, device=device, seed=seed)
        if self.env.hierarchical and period is None:
            raise ValueError(
                "period: a hierarchical spec needs a fixed or scripted CPG period (rsl_rl learns "
                "the low level only); e.g. period=0.5"
            )
        if not self.env.hierarchical and period is not None:
            raise ValueError("period: an end_to_end spec has no CPG; leave it None")
        if isinstance(period, (int, float)):
            lo, hi = spec.cpg.period
            if not lo <= period <= hi:
                raise ValueError(f"period: {period} s lies outside cpg.period [{lo}, {hi}]")
        self.period = period
        self.num_envs = self.env.num_envs
        self.num_actions = self.env.num_actions
        self.max_episode_length = self.env.constants.episode_steps
        self.device = device
        self.cfg = spec.model_dump(mode="json")
        self.cost_scale = spec.curriculum.k_c0
        self.diverged_total = 0
        self.iterations = 0  # advance_curriculum calls
        self._substep = 0  # low-level steps since the last CPG step
        self._diverged_seen = torch.zeros(1, dtype=torch.int32, device=device)

    # ------------------------------------------------------------------ VecEnv
    @property
    def episode_length_buf(self) -> torch.Tensor:
        """Steps into the current episode, per env (a copy; assigning writes the env's counters, which is
        what ``OnPolicyRunner.learn(init_at_random_ep_len=True)`` does)."""
        return self.env.torch.step.clone()

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.torch.step.copy_(torch.as_tensor(value).clamp(0, self.max_episode_length - 1))

    def get_observations(self) -> TensorDict:
        return TensorDict({"policy": self.env.torch.obs.clone()}, batch_size=[self.num_envs], device=self.device)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        env, t = self.env, self.env.torch
        if self._substep == 0:  # a CPG step first, as hgait's runner takes it (see Runner._collect)
            env.step_high(self._period() if env.hierarchical else None)
        self._substep = (self._substep + 1) % env.cpg_decimation
        env.step(actions)
        diverged = t.diverged_count.clone()  # device-side; take_diverged_count would sync every step
        new = diverged - self._diverged_seen
        self._diverged_seen.copy_(diverged)
        extras = {
            "time_outs": t.timeout.bool(),
            "log": {
                "/hgait/tracking_error": (self.env.world.torch.lin_vel_w[:, 0] - t.command).abs().mean(),
                "/hgait/cost_scale": torch.tensor(self.cost_scale),
                "/hgait/diverged_worlds": new.float().reshape(()),
            },
        }
        return self.get_observations(), t.reward.clone(), t.done.long(), extras

    def _period(self) -> torch.Tensor:
        t, n = self.env.torch, self.num_envs
        if callable(self.period):
            period = torch.as_tensor(self.period(t.command.clone()), dtype=torch.float32, device=self.device)
        else:
            period = torch.full((n,), float(self.period), device=self.device)
        return period.reshape(n, 1)

    # ------------------------------------------------------------------ once per iteration
    def advance_curriculum(self) -> float:
        """What hgait's Runner does after each update: k_c ← k_c^rate (returned; the spec's curriculum
        rate, for a run of ``spec.train.iterations`` iterations under ``schedule: budget``); the diverged-world
        counter folded into ``diverged_total``; every 10 iterations the contact-buffer overflow check
        (it raises, naming the size to set). Host syncs: once per iteration only."""
        self.cost_scale = self.spec.curriculum.advance(self.cost_scale, self.iterations, self.spec.train.iterations)
        self.env.set_cost_scale(self.cost_scale)
        self.diverged_total += self.env.take_diverged_count()
        self._diverged_seen.zero_()
        if self.iterations % 10 == 0:
            self.env.world.check_overflow()
        self.iterations += 1
        return self.cost_scale


def attach_curriculum(runner, env: GaitVecEnv) -> None:
    """Call ``env.advance_curriculum`` after every update of an rsl_rl ``OnPolicyRunner`` (its
    ``iteration_callbacks`` hook), as hgait's runner advances its curriculum."""
    runner.iteration_callbacks.append(lambda _runner, _it, _losses, _stats: env.advance_curriculum())


def rsl_rl_train_cfg(spec: GaitSpec, logger: str = "tensorboard") -> dict:
    """An ``OnPolicyRunner`` configuration with the spec's low-level PPO and policy settings (rsl_rl's
    names): its PPO hyperparameters, [hidden] MLPs with its activation, observation normalisation, the
    spec's initial std floored at its ``min_std``. rsl_rl's own defaults remain where hgait has no setting
    (a direct std clamped at the floor, PyTorch's initialisation, the normaliser updated after each
    update and unclipped, advantages normalised over the rollout)."""
    p, net = spec.ppo, spec.policy.low
    if spec.cpg.amplitude_std is not None:
        raise ValueError("cpg.amplitude_std: rsl_rl's GaussianDistribution takes one init_std for every action")
    if net.initial_min_std is not None:
        raise ValueError("policy.low.initial_min_std: rsl_rl's GaussianDistribution has a fixed std_range")
    critic_hidden = spec.policy.critic_hidden or net.hidden
    distribution = {
        "class_name": "GaussianDistribution",
        "init_std": net.init_std,
        "std_range": [max(net.min_std, 1e-6), 1e6],
        "learn_std": net.learn_std,
    }
    return {
        "num_steps_per_env": spec.train.rollout_steps,
        "save_interval": spec.train.checkpoint_every,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "logger": logger,
        "check_for_nan": True,
        "algorithm": {
            "class_name": "PPO",
            "learning_rate": p.learning_rate,
            "schedule": p.schedule,
            "desired_kl": p.desired_kl,
            "num_learning_epochs": p.epochs,
            "num_mini_batches": p.minibatches,
            "gamma": p.gamma,
            "lam": p.lam,
            "clip_param": p.clip,
            "value_loss_coef": p.value_coef,
            "entropy_coef": p.entropy_coef,
            "max_grad_norm": p.max_grad_norm,
            "use_clipped_value_loss": p.clipped_value_loss,
        },
        "actor": {**_mlp(net.hidden, net.activation), "distribution_cfg": distribution},
        "critic": _mlp(critic_hidden, net.activation),
    }


def _mlp(hidden, activation: str) -> dict:
    return {
        "class_name": "MLPModel",
        "hidden_dims": list(hidden),
        "activation": _activation(activation),
        "obs_normalization": True,
    }


def _activation(name: str) -> str:
    return {"leaky_relu": "lrelu"}.get(name, name)
