"""The CPG policy's own mean period per command, before the env clamps it to the CPG range: where an exported
controller's high level points when it sits at the clamp (a mean below the range's end means it is pushed there).

    python tools/cpg_period_means.py results/multigait results/seeds/multigait/seed-2 --commands 0.3,0.6,0.9,1.2,1.5
    python tools/cpg_period_means.py runs/NAME/checkpoints/latest.pt   # a training checkpoint: where it was then

Prints one JSON line per controller: its path, the CPG range, the mean period (s) at each command, the centre of
``train.random_period``'s command-following draws there (``draw: command``), and a checkpoint's iteration.
"""

from __future__ import annotations

import argparse
import json

import torch

from gaitspec import GaitSpec
from gaitspec.io import spec_from_yaml
from hgait_warp.analysis.evaluate import ControllerNotFound, load
from hgait_warp.sim.warp_log import configure
from hgait_warp.training.checkpoint import load_checkpoint
from hgait_warp.training.learners import make_learners
from hgait_warp.training.random_period import command_period


def cpg_means(controller, commands: list[float]) -> list[float]:
    """The exported CPG actor's output (its normaliser, then its MLP) at each command: the unclamped mean."""
    with torch.no_grad():
        cmd = torch.tensor(commands, dtype=torch.float32).unsqueeze(1)
        return controller.high_actor(controller.high_norm(cmd)).squeeze(1).tolist()


def checkpoint_means(path: str, commands: list[float]) -> tuple[list[float], GaitSpec, int]:
    """The same from a training checkpoint's CPG learner (its normaliser, then its actor's mean)."""
    state = load_checkpoint(path)
    spec = spec_from_yaml(state["spec_yaml"])
    _, high = make_learners(spec, 1, "cpu")
    high.actor_critic.load_state_dict(state["high"]["model"])
    if high.obs_normalizer is not None:
        high.obs_normalizer.load_state_dict(state["high"]["normalizer"])
    with torch.no_grad():
        means = high.act_inference(torch.tensor(commands, dtype=torch.float32).unsqueeze(1)).squeeze(1).tolist()
    return means, spec, int(state["iteration"])


def main() -> None:
    configure()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "controllers", nargs="+", help="trained hierarchical controllers (run folders or controller.pt)"
    )
    parser.add_argument("--commands", default="0.3,0.6,0.9,1.2,1.5", help="m/s")
    args = parser.parse_args()
    commands = [float(c) for c in args.commands.split(",")]
    for path in args.controllers:
        iteration = None
        try:
            controller, spec = load(path, "cpu")
        except ControllerNotFound:  # not an exported controller: a training checkpoint, or an error of its own
            values, spec, iteration = checkpoint_means(path, commands)
        else:
            if spec.controller != "hierarchical":
                raise SystemExit(f"{path}: an end-to-end controller has no CPG policy")
            values = cpg_means(controller, commands)
        means = {str(c): round(m, 4) for c, m in zip(commands, values)}
        row = {"controller": path, "cpg_period": list(spec.cpg.period), "mean_period": means}
        draws = spec.train.random_period
        if draws.fraction > 0 and draws.draw == "command":
            line = command_period(torch.tensor(commands), draws.period or spec.cpg.period, spec.command.velocity)
            row["draws_centre"] = {str(c): round(float(t), 4) for c, t in zip(commands, line)}
        if iteration is not None:
            row["iteration"] = iteration
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
