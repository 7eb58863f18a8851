"""Which mean period does a CPG policy with exploration noise prefer? The policy gradient climbs the reward
averaged over its samples, E[R(clamp(mu + std * eps))], eps ~ N(0, 1), where the env clamps each sampled
period to the CPG range; this is not the reward's own best period when the reward falls off unevenly around
it or the clamp is near. R(T) comes from ``tools/reward_vs_period.py``'s lines (linear between the held
periods, and beyond the last two).

    python tools/noisy_reward.py RUN/reward-vs-period-1.5.jsonl --floor 0.1 --stds 0.02,0.05,0.1

Prints one JSON line per std: the best mean (a mean below the floor means: at the clamp) and its reward.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

# E[f(eps)], eps ~ N(0, 1), as a dense sum over +-6: R is only piecewise linear, where Gauss-Hermite errs at the kinks
NODES = np.linspace(-6.0, 6.0, 4001)
WEIGHTS = np.exp(-0.5 * NODES**2) / np.exp(-0.5 * NODES**2).sum()


def reward_at(periods: np.ndarray, held: np.ndarray, reward: np.ndarray) -> np.ndarray:
    """R(T) linear between the held periods and extrapolated linearly beyond the first two and last two."""
    out = np.interp(periods, held, reward)
    lo, hi = periods < held[0], periods > held[-1]
    out[lo] = reward[0] + (periods[lo] - held[0]) * (reward[1] - reward[0]) / (held[1] - held[0])
    out[hi] = reward[-1] + (periods[hi] - held[-1]) * (reward[-1] - reward[-2]) / (held[-1] - held[-2])
    return out


def noisy_reward(mean: float, std: float, floor: float, ceiling: float, held, reward) -> float:
    """E[R(clamp(mean + std * eps, floor, ceiling))]."""
    periods = np.clip(mean + std * NODES, floor, ceiling)
    return float(WEIGHTS @ reward_at(periods, np.asarray(held, float), np.asarray(reward, float)))


def best_mean(std: float, floor: float, ceiling: float, held, reward, step: float = 0.0025) -> tuple[float, float]:
    """The mean on a grid from 3 std below the floor to the last held period that maximises the noisy reward."""
    means = np.arange(floor - 3 * std, max(held) + step / 2, step)
    values = [noisy_reward(m, std, floor, ceiling, held, reward) for m in means]
    i = int(np.argmax(values))
    return float(means[i]), values[i]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("lines", help="reward_vs_period.py's output (one JSON line per held period)")
    parser.add_argument("--floor", type=float, required=True, help="the CPG range's lower end, s")
    parser.add_argument("--ceiling", type=float, default=1.2, help="the CPG range's upper end, s")
    parser.add_argument("--stds", default="0.02,0.05,0.1", help="the CPG policy's period stds, s")
    args = parser.parse_args()
    rows = sorted((json.loads(line) for line in open(args.lines) if line.strip()), key=lambda r: r["period"])
    held, reward = [r["period"] for r in rows], [r["reward"] for r in rows]
    if len(held) < 2 or held[0] < args.floor:
        raise SystemExit(f"{args.lines}: needs two held periods or more, none below --floor {args.floor}")
    best = held[int(np.argmax(reward))]
    for std in (float(s) for s in args.stds.split(",")):
        mean, value = best_mean(std, args.floor, args.ceiling, held, reward)
        at_clamp = mean <= args.floor
        print(
            json.dumps(
                {
                    "std": std,
                    "best_mean": round(mean, 4),
                    "period": round(max(mean, args.floor), 4),
                    "at_clamp": at_clamp,
                    "noisy_reward": round(value, 4),
                    "reward_best_period": best,
                }
            )
        )


if __name__ == "__main__":
    main()
