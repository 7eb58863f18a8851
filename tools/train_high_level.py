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

from gaitspec.overrides import apply_overrides
from hgait_warp.env import GaitEnv
from hgait_warp.evaluate import load
from hgait_warp.ppo import PPO
from hgait_warp.runner import period_bounds

PROBE = (0.3, 0.6, 0.9, 1.2, 1.5)


def main() -> None:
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
    spec = apply_overrides(spec, args.overrides)
    torch.manual_seed(args.seed)  # the high level's initial weights
    env = GaitEnv(spec, args.envs, device=args.device, seed=args.seed + 4)
    env.set_cost_scale(args.cost_scale)
    steps, k = spec.train.rollout_steps, env.cpg_decimation
    high = PPO.from_spec(spec.policy.high, spec.policy.critic_hidden, spec.high_ppo(), args.envs, steps // k, 1, 1,
                         args.device, output_bias=[spec.cpg.initial_period], seed=args.seed,
                         action_bounds=period_bounds(spec))  # fmt: skip
    t, lin_vel = env.torch, env.world.torch.lin_vel_w
    probe = torch.tensor(PROBE, device=args.device).unsqueeze(1)
    start = time.time()
    for it in range(1, args.iterations + 1):
        track = torch.zeros((), device=args.device)
        with torch.inference_mode():
            for _ in range(steps // k):
                env.step_high(high.act(t.obs_high))
                valid = torch.ones(args.envs, dtype=torch.bool, device=args.device)
                for _ in range(k):
                    env.step(controller.act_low(t.obs))
                    valid &= t.valid.bool()
                    track += (lin_vel[:, 0] - t.command).abs().mean()
                high.process_env_step(t.high_reward, t.high_done.bool(), t.high_timeout.bool(), valid)
            high.compute_returns(t.obs_high)
        stats = high.update()
        if it % 10 == 0 or it == args.iterations:
            periods = high.act_inference(probe).squeeze(1).tolist()
            print(json.dumps({"iteration": it, "tracking_error": round(float(track) / steps, 3),
                              "kl": round(float(stats["kl"]), 5), "lr": stats["lr"],
                              "period_at": dict(zip(map(str, PROBE), (round(p, 3) for p in periods))),
                              "seconds": round(time.time() - start)}), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
