"""Where one training iteration's time goes: torch.profiler over a few iterations of a spec's Runner.

    python tools/profile_iteration.py specs/multigait.yaml --device cuda --num-envs 16384

Prints the wall time of the rollout (and its env steps) and of the two updates, then the ops that take
the most host time and the most device time (torch ops, Warp graph launches, kernels).
"""

from __future__ import annotations

import argparse
import time

import torch
from torch.profiler import ProfilerActivity, profile

from gaitspec import load_spec
from gaitspec.overrides import apply_overrides
from hgait_warp.analysis.bench import iteration_split, timed
from hgait_warp.sim.env import GaitEnv
from hgait_warp.training.runner import Runner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("spec")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--num-envs", type=int, default=16384)
    parser.add_argument("--iterations", type=int, default=2, help="profiled iterations (after 2 warm-up ones)")
    parser.add_argument("--top", type=int, default=20)
    parser.add_argument(
        "--cuda-graph",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="replay the rollout and the updates as CUDA graphs (GPU; the default)",
    )
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE")
    args = parser.parse_args()

    spec = apply_overrides(load_spec(args.spec), args.overrides)
    runner = Runner(spec, GaitEnv(spec, args.num_envs, device=args.device), cuda_graph=args.cuda_graph)
    for _ in range(2):
        runner.step()
    rollout, update = iteration_split(runner, args.device, args.iterations)
    env_step = timed(runner.env.step, args.device, 20)
    steps = spec.train.rollout_steps
    print(
        f"{args.num_envs} envs, {steps} steps per iteration: rollout {rollout * 1e3:.1f} ms "
        f"(env steps {env_step * steps * 1e3:.1f} ms), updates {update * 1e3:.1f} ms"
    )

    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if args.device.startswith("cuda") else [])
    with profile(activities=activities) as prof:
        start = time.perf_counter()
        for _ in range(args.iterations):
            runner.step()
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()
    print(f"profiled {args.iterations} iterations: {(time.perf_counter() - start) / args.iterations * 1e3:.1f} ms each")
    averages = prof.key_averages()
    print(averages.table(sort_by="self_cpu_time_total", row_limit=args.top))
    if args.device.startswith("cuda"):
        print(averages.table(sort_by="self_cuda_time_total", row_limit=args.top))


if __name__ == "__main__":
    main()
