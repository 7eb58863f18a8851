"""The CPG policy's own mean period per command, before the env clamps it to the CPG range: where an exported
controller's high level points when it sits at the clamp (a mean below the range's end means it is pushed there).

    python tools/cpg_period_means.py results/multigait results/seeds/multigait/seed-2 --commands 0.3,0.6,0.9,1.2,1.5

Prints one JSON line per controller: its path, the CPG range and the mean period (s) at each command.
"""

from __future__ import annotations

import argparse
import json

import torch

from hgait_warp.analysis.evaluate import load
from hgait_warp.sim.warp_log import configure


def cpg_means(controller, commands: list[float]) -> list[float]:
    """The exported CPG actor's output (its normaliser, then its MLP) at each command: the unclamped mean."""
    with torch.no_grad():
        cmd = torch.tensor(commands, dtype=torch.float32).unsqueeze(1)
        return controller.high_actor(controller.high_norm(cmd)).squeeze(1).tolist()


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
        controller, spec = load(path, "cpu")
        if spec.controller != "hierarchical":
            raise SystemExit(f"{path}: an end-to-end controller has no CPG policy")
        means = {str(c): round(m, 4) for c, m in zip(commands, cpg_means(controller, commands))}
        print(json.dumps({"controller": path, "cpg_period": list(spec.cpg.period), "mean_period": means}), flush=True)


if __name__ == "__main__":
    main()
