"""What one training iteration reports: the runner returns it, the loggers print and record it."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class IterationStats:
    iteration: int
    env_steps: int
    steps_per_s: float
    reward: float  # mean low-level reward per step
    episode_reward: float  # mean return of episodes that ended this iteration
    episode_length: float
    tracking_error: float  # mean |v_x − v_cmd| over the rollout, m/s
    cost_scale: float
    terms: dict[str, float]
    gait_share: dict[str, float]  # fraction of env-steps spent in each gait
    low: dict[str, float]
    high: dict[str, float] = field(default_factory=dict)
    diverged: int = 0
    falls: float = 0.0

    def scalars(self) -> dict[str, float]:
        out = {
            "perf/steps_per_s": self.steps_per_s,
            "train/reward": self.reward,
            "train/episode_reward": self.episode_reward,
            "train/episode_length": self.episode_length,
            "train/tracking_error": self.tracking_error,
            "train/cost_scale": self.cost_scale,
            "train/falls_per_step": self.falls,
            "train/diverged_worlds": float(self.diverged),
        }
        out.update({f"cost/{k}": v for k, v in self.terms.items()})
        out.update({f"gait/{k}": v for k, v in self.gait_share.items()})
        out.update({f"low/{k}": v for k, v in self.low.items()})
        out.update({f"high/{k}": v for k, v in self.high.items()})
        return out
