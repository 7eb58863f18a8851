"""Which CPG period does the reward prefer? The low level of a trained hierarchical controller walks at one
command with the period held at each of several values; per period, the reward per low-level step, each
cost term's share of it, the tracking error, the speed and |v_y| + |v_z| (the first --warmup seconds left
out).

    python tools/reward_vs_period.py results/multigait --command 1.2 --periods 0.1,0.13,0.18 --cost-scale 0.498

Prints one JSON line per period. The high level maximises this reward, not the tracking error alone: where
they disagree, the high level is right to pick what it picks.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from gaitspec.overrides import apply_overrides
from hgait_warp.analysis.evaluate import load, rollout
from hgait_warp.gait.costs import TERM_NAMES
from hgait_warp.sim.warp_log import configure


def main() -> None:
    configure()  # Warp's greeting and module loads off stdout, which carries the JSON
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("controller", help="a trained hierarchical controller (run folder or controller.pt)")
    parser.add_argument("--command", type=float, default=1.2, help="m/s")
    parser.add_argument("--periods", default="0.1,0.13,0.18,0.25", help="CPG periods to hold, s")
    parser.add_argument("--envs", type=int, default=4, help="envs per period")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--warmup", type=float, default=2.0)
    parser.add_argument("--cost-scale", type=float, default=None, help="k_c (default: the spec's k_c0)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="score under other costs, e.g. costs.linear_velocity_error=forward",
    )
    args = parser.parse_args()

    controller, spec = load(args.controller, args.device)
    spec = apply_overrides(spec, args.overrides)
    start = int(round(args.warmup / spec.timing.control_dt))
    for period in (float(p) for p in args.periods.split(",")):
        run = rollout(
            controller,
            spec,
            np.full(args.envs, args.command),
            args.seconds,
            args.device,
            perturb_seconds=args.warmup / 2,
            period=period,
            cost_scale=args.cost_scale,
        )
        alive = run.alive[start:]
        terms = run.reward_terms[start:][alive]
        print(
            json.dumps(
                {
                    "period": period,
                    "reward": round(float(run.reward[start:][alive].mean()), 4),
                    "tracking_error": round(float(np.abs(run.velocity - run.command)[start:][alive].mean()), 4),
                    "speed": round(float(run.velocity[start:][alive].mean()), 3),
                    "velocity_yz": round(float(run.velocity_yz[start:][alive].mean()), 3),
                    "terms": {name: round(float(v), 4) for name, v in zip(TERM_NAMES, terms.mean(0))},
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
