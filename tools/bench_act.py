"""The rollout's work outside the env step, alone: both learners' act (normaliser, MLPs, noise, log-prob) and
storage writes for one rollout of the spec's length, on fixed observations, op by op and as one CUDA graph, and
optionally with each learner's act core ``torch.compile``d (PPO's ``compile_act``; issue 21: what fusing the act
path can save).

    python tools/bench_act.py specs/multigait.yaml --device cuda --num-envs 16384 --compile

Prints one JSON line per variant: ms per rollout (mean over --repeats after the warm-up and the capture).
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from gaitspec.io import load_spec
from hgait_warp.cuda_graph import Graphed
from hgait_warp.gait.constants import gait_constants
from hgait_warp.training.learners import make_learners


def rollout_fn(spec, num_envs: int, device: str, compiled: bool):
    """One rollout's learner-side ops (what ``Runner._collect`` does around the env steps), as a closure."""
    torch.manual_seed(spec.seed)
    low, high = make_learners(spec, num_envs, device, compile_act=compiled)
    k = gait_constants(spec)
    cpg = spec.timing.cpg_decimation
    steps = spec.train.rollout_steps // cpg * cpg
    gen = torch.Generator(device=device).manual_seed(0)
    obs = torch.randn(num_envs, k.num_obs_low, generator=gen, device=device)
    obs_high = torch.rand(num_envs, 1, generator=gen, device=device) + 0.1
    reward = torch.randn(num_envs, generator=gen, device=device)
    zero, one = torch.zeros(num_envs, device=device), torch.ones(num_envs, device=device)

    def run() -> torch.Tensor:
        low.storage.clear()
        if high is not None:
            high.storage.clear()
        with torch.inference_mode():
            for step in range(steps):
                if high is not None and step % cpg == 0:
                    high.act(obs_high)
                low.act(obs)
                low.process_env_step(reward, zero, zero, one)
                if high is not None and (step + 1) % cpg == 0:
                    high.process_env_step(reward, zero, zero, one)
            low.compute_returns(obs)
            if high is not None:
                high.compute_returns(obs_high)
        return low.storage.returns

    generators = [low.generator] + ([high.generator] if high is not None else [])
    return run, generators, low


def time_ms(fn, device: str, repeats: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    return (time.perf_counter() - start) / repeats * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("spec")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--num-envs", type=int, default=None, help="default: the spec's")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--compile", action="store_true", help="also time torch.compile'd act (first call compiles)")
    args = parser.parse_args()
    spec = load_spec(args.spec)
    n = args.num_envs or spec.train.num_envs
    cuda = args.device.startswith("cuda")
    variants = [("op by op", False, False)] + ([("graph", False, True)] if cuda else [])
    if args.compile:
        variants += [("compiled", True, False)] + ([("compiled, graph", True, True)] if cuda else [])
    for name, compiled, graphed in variants:
        run, generators, _ = rollout_fn(spec, n, args.device, compiled)
        fn = Graphed(f"the {name} act path", run, generators) if graphed else run
        start = time.perf_counter()
        fn()  # warm-up (and the compile)
        first_s = time.perf_counter() - start
        ms = time_ms(fn, args.device, args.repeats, warmup=1)
        device = torch.cuda.get_device_name() if cuda else "cpu"
        print(
            json.dumps(
                {
                    "variant": name,
                    "num_envs": n,
                    "rollout_steps": spec.train.rollout_steps,
                    "ms_per_rollout": round(ms, 2),
                    "first_call_s": round(first_s, 1),
                    "device": device,
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
