"""Where one training iteration's time goes: torch.profiler over a few iterations of a spec's Runner.

    python tools/profile_iteration.py specs/multigait.yaml --device cuda --num-envs 16384

Prints the wall time of the rollout (and its env steps) and of the two updates, then the ops that take
the most host time and the most device time (torch ops, Warp graph launches, kernels).

    python tools/profile_iteration.py specs/multigait.yaml --device cpu --num-envs 16 --count-ops

counts instead the torch ops that one rollout (per low-level step) and each learner's update dispatch, op
by op: the number of nodes a CUDA graph of them replays, the same on every device.
"""

from __future__ import annotations

import argparse
import collections
import time

import torch
from torch.profiler import ProfilerActivity, profile
from torch.utils._python_dispatch import TorchDispatchMode

from gaitspec import load_spec
from gaitspec.overrides import apply_overrides
from hgait_warp.analysis.bench import iteration_split, timed
from hgait_warp.sim.env import GaitEnv
from hgait_warp.training.runner import Runner


class OpCounter(TorchDispatchMode):
    """Counts the aten ops dispatched inside it, by name, and which of them are views (no kernel)."""

    def __init__(self):
        super().__init__()
        self.ops: collections.Counter[str] = collections.Counter()
        self.views = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.ops[func.overloadpacket.__name__] += 1
        self.views += func.is_view
        return func(*args, **(kwargs or {}))


def count_ops(runner: Runner, top: int) -> None:
    """One rollout's ops per low-level step and each update's ops (op by op; after a warm-up iteration)."""
    steps = runner.spec.train.rollout_steps
    parts = [("rollout", runner.rollout, steps)] + [
        (f"{n} update", p.update, 1) for n, p in zip(("low", "high"), runner.learners())
    ]
    for name, fn, per in parts:
        with OpCounter() as counter:
            fn()
        total = sum(counter.ops.values())
        unit = " per low-level step" if per > 1 else ""
        print(f"{name}: {total / per:.1f} ops{unit}, {(total - counter.views) / per:.1f} of them not views")
        print("  " + ", ".join(f"{op} {n / per:.1f}" for op, n in counter.ops.most_common(top)))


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
    parser.add_argument("--count-ops", action="store_true", help="count the torch ops instead of timing (op by op)")
    parser.add_argument(
        "--compile-updates", action="store_true", help="torch.compile each learner's loss (hgait train's)"
    )
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE")
    args = parser.parse_args()

    spec = apply_overrides(load_spec(args.spec), args.overrides)
    runner = Runner(
        spec,
        GaitEnv(spec, args.num_envs, device=args.device),
        cuda_graph=args.cuda_graph and not args.count_ops,
        compile_updates=args.compile_updates,
    )
    if args.count_ops:
        runner.step()
        return count_ops(runner, args.top)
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
