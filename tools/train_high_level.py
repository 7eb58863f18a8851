"""Train only the high level (the CPG period policy) of a spec over the frozen low level of a trained
controller, on any device: does the high level find the command -> period map, and with which settings?

    python tools/train_high_level.py results/pace --iterations 110 --envs 64 --set policy.high.noise_hold=20

Prints one JSON line every 10 iterations: the mean |v - v_cmd| of the iteration and the period the
high level's mean picks at 0.3 / 0.6 / 0.9 / 1.2 / 1.5 m/s. The low level acts deterministically.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from gaitspec.overrides import OverrideError, apply_overrides
from hgait_warp.analysis.evaluate import load
from hgait_warp.analysis.metrics import PAPER_COMMANDS
from hgait_warp.sim.env import GaitEnv
from hgait_warp.sim.warp_log import configure
from hgait_warp.training.runner import Runner

PROBE = PAPER_COMMANDS


class FrozenLowLevel:
    """A trained controller's low level in the runner's place of the low-level learner: it acts
    deterministically and learns nothing."""

    obs_normalizer = None

    def __init__(self, controller):
        self.controller = controller

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return self.controller.act_low(obs)

    def process_env_step(self, *transition) -> None:
        pass

    def compute_returns(self, last_obs: torch.Tensor) -> None:
        pass

    def update(self) -> dict:
        return {}


def main() -> None:
    configure()  # Warp's greeting and module loads off stdout, which carries the JSON
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("controller", help="a trained hierarchical controller (run folder or controller.pt)")
    parser.add_argument("--iterations", type=int, default=110)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--cost-scale", type=float, default=0.45, help="k_c held fixed (where 8-min runs end)")
    parser.add_argument("--seed", type=int, default=3, help="the high level's init and noise (the worlds: seed + 4)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE")
    args = parser.parse_args()

    controller, spec = load(args.controller, args.device)
    # k_c is held at --cost-scale (the runner's curriculum is the identity), so no schedule's bounds apply
    held = ["curriculum.schedule=iteration", f"curriculum.k_c0={args.cost_scale}"]
    try:
        spec = apply_overrides(spec, args.overrides).model_copy(update={"seed": args.seed})
        # the budget is --iterations, so that what a spec schedules over it (policy.high.initial_min_std) fits
        spec = apply_overrides(spec, [f"train.num_envs={args.envs}", f"train.iterations={args.iterations}", *held])
    except OverrideError as exc:
        parser.error(str(exc))
    torch.manual_seed(args.seed)  # the high level's initial weights, as hgait train seeds them
    env = GaitEnv(spec, args.envs, device=args.device, seed=args.seed + 4)
    runner = Runner(spec, env, cuda_graph=False, low=FrozenLowLevel(controller), curriculum=lambda k_c: k_c)
    probe = torch.tensor(PROBE, device=args.device).unsqueeze(1)
    start = time.time()
    for it in range(1, args.iterations + 1):
        stats = runner.step()
        if it % 10 == 0 or it == args.iterations:
            periods = runner.high.act_inference(probe).squeeze(1).tolist()
            print(
                json.dumps(
                    {
                        "iteration": it,
                        "tracking_error": round(stats.tracking_error, 3),
                        "kl": round(stats.high["kl"], 5),
                        "lr": stats.high["lr"],
                        "std": round(stats.high["std"], 4),
                        "period_at": dict(zip(map(str, PROBE), (round(p, 3) for p in periods))),
                        "seconds": round(time.time() - start),
                    }
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
