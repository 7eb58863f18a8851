"""PPO in torch (rsl_rl-style): actor-critic, observation normaliser, rollout storage, algorithm.

Pure torch, device-agnostic; nothing here imports Warp or MuJoCo.
"""

from .modules import ActorCritic
from .normalizer import EmpiricalNormalization
from .ppo import PPO, adaptive_lr, all_reduce_grads, bounds_loss, gaussian_kl, masked_mean, ppo_loss
from .storage import Batch, RolloutStorage, gae

__all__ = [
    "PPO",
    "ActorCritic",
    "EmpiricalNormalization",
    "RolloutStorage",
    "Batch",
    "gae",
    "ppo_loss",
    "bounds_loss",
    "gaussian_kl",
    "adaptive_lr",
    "masked_mean",
    "all_reduce_grads",
]
