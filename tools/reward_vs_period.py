"""Which CPG period does the reward prefer? The low level of a trained hierarchical controller walks at one
command with the period held at each of several values; per period, the reward per low-level step, each
cost term's share of it, the tracking error, the speed and |v_y| + |v_z| (the first --warmup seconds left
out).

    python tools/reward_vs_period.py results/multigait --command 1.2 --periods 0.1,0.13,0.18 --cost-scale 0.498

Prints one JSON line per period. The high level maximises this reward, not the tracking error alone: where
they disagree, the high level is right to pick what it picks.

With --noise STD the period is not held but redrawn every --hold seconds as clamp(T + STD eps) in each env, as the
CPG policy explores around a mean T during training (the same draws for every T): the reward that policy climbs,
the transients of each change included.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from gaitspec.overrides import apply_overrides
from hgait_warp.analysis.evaluate import load, rollout
from hgait_warp.gait.costs import TERM_NAMES
from hgait_warp.sim.warp_log import configure


def noisy_period(spec, mean: float, std: float, hold: float, envs: int, seed: int, device: str):
    """An (envs, 1) period tensor redrawn as clamp(mean + std eps) every ``hold`` s, and the rollout's on_step
    hook that redraws it; eps from ``seed``, the same sequence whatever the mean."""
    lo, hi = spec.cpg.period
    gen = torch.Generator().manual_seed(seed)
    hold_steps = max(1, int(round(hold / spec.timing.control_dt)))
    period = torch.empty(envs, 1, device=device)

    def draw() -> None:
        period.copy_((mean + std * torch.randn(envs, 1, generator=gen)).clamp(lo, hi))

    def on_step(done: int, _steps: int) -> None:
        if done % hold_steps == 0:
            draw()

    draw()
    return period, on_step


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
    parser.add_argument("--noise", type=float, default=0.0, help="the CPG policy's period std around each T, s")
    parser.add_argument("--hold", type=float, default=1.0, help="seconds one noise draw is held (noise_hold)")
    parser.add_argument("--seed", type=int, default=0, help="the noise draws")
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
        held, on_step = period, None
        if args.noise > 0:
            held, on_step = noisy_period(spec, period, args.noise, args.hold, args.envs, args.seed, args.device)
        run = rollout(
            controller,
            spec,
            np.full(args.envs, args.command),
            args.seconds,
            args.device,
            perturb_seconds=args.warmup / 2,
            period=held,
            cost_scale=args.cost_scale,
            on_step=on_step,
        )
        alive = run.alive[start:]
        terms = run.reward_terms[start:][alive]
        print(
            json.dumps(
                {
                    "period": period,
                    **({"noise": args.noise, "hold": args.hold} if args.noise > 0 else {}),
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
