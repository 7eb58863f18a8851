"""How much a controller's thighs swing: the low level's raw amplitude output and A = relu(raw) at fixed commands.

    python tools/amplitude_by_command.py results/multigait --commands 0.3,0.9,1.5

Per command, over 4 envs after the first second of a 3 s evaluation rollout (deterministic policy): the raw
amplitude's mean and 10th / 90th percentiles, the mean A = max(raw, 0), and the mean |calf output| (the
thigh target swings by action_scale * A rad, each calf target by action_scale * its output).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from hgait_warp.analysis.evaluate import load, rollout


class Recorder:
    """A controller that keeps every low-level action it gives."""

    def __init__(self, controller):
        self.controller, self.actions = controller, []

    def act_high(self, obs):
        return self.controller.act_high(obs)

    def act_low(self, obs):
        action = self.controller.act_low(obs)
        self.actions.append(action.clone())
        return action


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders or controller.pt files")
    parser.add_argument("--commands", default="0.3,0.9,1.5")
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    for run in args.runs:
        controller, spec = load(run, "cpu")
        skip = round(1.0 / spec.timing.control_dt)
        for command in (float(c) for c in args.commands.split(",")):
            rec = Recorder(controller)
            with torch.inference_mode():
                rollout(rec, spec, torch.full((4,), command), args.seconds, "cpu")
            actions = torch.stack(rec.actions)[skip:]
            raw = actions[..., 0]
            print(
                f"{run} {command:.1f} m/s: raw A mean {raw.mean():+.3f} [p10 {raw.quantile(0.1):+.3f}, "
                f"p90 {raw.quantile(0.9):+.3f}], A {raw.clamp_min(0).mean():.3f}, |calf| {actions[..., 1:5].abs().mean():.3f}"
            )


if __name__ == "__main__":
    main()
