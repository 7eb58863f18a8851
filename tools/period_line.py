"""The CPG policy's mean period over the command, read off trained controllers (``controller.act_high``: the mean,
clamped to the spec's period range), beside the period draws' line of ``train.random_period.draw: command``.

    python tools/period_line.py results/trot results/pace --commands 0.1,0.2,0.3,0.6,1.5

Prints one JSON line per controller, then one for the draws' line of the first controller's spec.
"""

from __future__ import annotations

import argparse
import json

import torch

from hgait_warp.analysis.evaluate import load
from hgait_warp.sim.warp_log import configure
from hgait_warp.training.random_period import command_period


def draws_line(spec, commands: list[float]) -> list[float]:
    """The centre of the spec's command-following period draws at each command."""
    period = spec.train.random_period.period or spec.cpg.period
    return command_period(torch.tensor(commands, dtype=torch.float64), period, spec.command.velocity).tolist()


def main() -> None:
    configure()  # Warp's greeting and module loads off stdout, which carries the JSON
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("controllers", nargs="+", help="trained hierarchical controllers (run folders or .pt)")
    parser.add_argument("--commands", default="0.1,0.2,0.25,0.3,0.35,0.4,0.5,0.6,0.9,1.2,1.5", help="m/s")
    args = parser.parse_args()
    commands = [float(c) for c in args.commands.split(",")]
    first = None
    for path in args.controllers:
        controller, spec = load(path, "cpu")
        if spec.controller != "hierarchical":
            parser.error(f"{path}: an end-to-end controller has no CPG policy")
        first = first or spec
        periods = controller.act_high(torch.tensor(commands).unsqueeze(1)).squeeze(1).tolist()
        print(json.dumps({"controller": path, "commands": commands, "period": [round(p, 3) for p in periods]}))
    line = [round(p, 3) for p in draws_line(first, commands)]
    print(json.dumps({"controller": "the draws' line", "commands": commands, "period": line}))


if __name__ == "__main__":
    main()
