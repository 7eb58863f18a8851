"""Time the learners' PPO updates of a spec at its sizes, op by op and as CUDA graphs (ppo.py's
``cuda_graph``), on synthetic rollouts: the update alone, without Warp or MuJoCo, on any torch device.

    python tools/bench_update.py specs/multigait.yaml --device cuda --num-envs 16384 --repeats 5

Prints one JSON line per learner: milliseconds per update op by op and graphed (the mean of ``repeats``
updates after two warm-up ones, the second of which captures the graph), the graph's speedup, and the first
update's seconds (with ``--compile``, the compile's).
``--minibatches``, ``--matmul-precision high`` (TF32 matmuls on a GPU: other numbers than float32's) and
``--compile`` (the loss torch.compile'd) time what the issue-21 levers would give, without changing the spec.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from gaitspec.io import load_spec
from hgait_warp.ppo import PPO
from hgait_warp.training.learners import make_learners


def learners(spec, num_envs: int, device: str, cuda_graph: bool, compile_loss: bool = False) -> dict[str, PPO]:
    """The runner's learners, without an env."""
    torch.manual_seed(spec.seed)
    low, high = make_learners(spec, num_envs, device, cuda_graph=cuda_graph, compile_loss=compile_loss)
    return {"low": low} | ({"high": high} if high is not None else {})


def fill(ppo: PPO, gen: torch.Generator) -> None:
    """A rollout of random observations and rewards through the learner's own act()."""
    storage, dev = ppo.storage, ppo.device
    n, obs_dim = storage.num_envs, storage.obs_dim
    ones = torch.ones(n, device=dev)
    with torch.inference_mode():
        for _ in range(storage.num_steps):
            obs = torch.randn(n, obs_dim, generator=gen, device=dev)
            ppo.act(obs)
            ppo.process_env_step(torch.randn(n, generator=gen, device=dev), ones * 0, ones * 0, ones)
        ppo.compute_returns(obs)


def time_updates(ppo: PPO, repeats: int) -> tuple[float, float]:
    """(mean s per update after two warm-up ones, the first update's s: with --compile, the compile too)."""
    gen = torch.Generator(device=ppo.device).manual_seed(0)
    total, first = 0.0, 0.0
    for i in range(2 + repeats):  # op by op, then (graphed) the capture
        fill(ppo, gen)
        if ppo.device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        ppo.update()
        if ppo.device.type == "cuda":
            torch.cuda.synchronize()
        elapsed = time.perf_counter() - start
        first = elapsed if i == 0 else first
        total += elapsed * (i >= 2)
    return total / repeats, first


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("spec")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--num-envs", type=int, default=None, help="default: the spec's")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--minibatches", type=int, default=None, help="default: the spec's ppo.minibatches")
    parser.add_argument("--matmul-precision", choices=("highest", "high", "medium"), default="highest")
    parser.add_argument("--compile", action="store_true", help="the loss as torch.compile'd functions (compile_loss)")
    args = parser.parse_args()
    spec = load_spec(args.spec)
    if args.minibatches:
        spec = spec.model_copy(update={"ppo": spec.ppo.model_copy(update={"minibatches": args.minibatches})})
    torch.set_float32_matmul_precision(args.matmul_precision)
    n = args.num_envs or spec.train.num_envs
    eager = learners(spec, n, args.device, cuda_graph=False, compile_loss=args.compile)
    graphed = learners(spec, n, args.device, cuda_graph=True, compile_loss=args.compile)
    for level in eager:
        (t_eager, first), (t_graph, _) = (
            time_updates(eager[level], args.repeats),
            time_updates(graphed[level], args.repeats),
        )
        print(
            json.dumps(
                {
                    "learner": level,
                    "num_envs": n,
                    "samples": eager[level].storage.num_steps * n,
                    "update_ms": round(t_eager * 1e3, 2),
                    "update_graph_ms": round(t_graph * 1e3, 2),
                    "speedup": round(t_eager / t_graph, 2),
                    "first_update_s": round(first, 2),
                    "minibatches": spec.ppo.minibatches,
                    "matmul_precision": args.matmul_precision,
                    "compiled": args.compile,
                    "device": str(torch.cuda.get_device_name()) if args.device.startswith("cuda") else "cpu",
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
