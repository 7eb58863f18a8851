"""Time the observation normaliser's per-act update (issue 21's act path) as it is and with its two column
sums as float64 matrix products, at a spec's observation sizes, on any torch device.

    python tools/bench_normalizer.py specs/multigait.yaml --device cuda --num-envs 4096,16384,65536

A GPU profile of a graphed rollout puts torch's column reduction (reduce_kernel over [envs, obs] float64)
among the costliest kernels outside physics; a reduction over the rows of a narrow matrix is a known weak
case of torch's reduce kernels, and a product with a row of ones the usual way round. The candidate gives
the same mean and an M2 equal to float64 rounding, so it is kept here, not in ``ppo/normalizer.py``, until
a GPU says whether it pays (BENCHMARKS.md). Prints one JSON line per learner and env count: µs per update
(the mean over ``--repeats`` updates, replayed as one CUDA graph on a GPU) both ways, and the largest
relative difference of the candidate's statistics.
"""

from __future__ import annotations

import argparse
import json
import time
from unittest import mock

import torch

from gaitspec.io import load_spec
from hgait_warp.ppo import normalizer
from hgait_warp.ppo.normalizer import EmpiricalNormalization
from hgait_warp.training.learners import make_learners


def batch_stats_matmul(x: torch.Tensor, mask: torch.Tensor) -> normalizer.Stats:
    """normalizer.batch_stats with the column sums as (1 x B) @ (B x D) float64 products."""
    m = mask.reshape(-1, *([1] * (x.dim() - 1)))
    x = torch.where(m, x, 0.0).to(torch.float64)  # masked rows may hold NaN/inf
    rows = m.reshape(1, -1).to(torch.float64)  # 1 for a counted row
    n = rows.sum()
    mean = (rows @ x.reshape(x.shape[0], -1)).reshape(x.shape[1:]) / n.clamp_min(1.0)
    m2 = (rows @ (x - mean).square().reshape(x.shape[0], -1)).reshape(x.shape[1:])
    return n, mean, m2


def time_update(obs: torch.Tensor, repeats: int, candidate: bool) -> tuple[float, EmpiricalNormalization]:
    """µs per ``update(obs)`` of a fresh normaliser, and the normaliser after the timed updates."""
    norm = EmpiricalNormalization(obs.shape[1]).to(obs.device)
    stats = batch_stats_matmul if candidate else normalizer.batch_stats
    with mock.patch.object(normalizer, "batch_stats", stats):
        if obs.device.type != "cuda":
            norm.update(obs)  # warm-up
            start = time.perf_counter()
            for _ in range(repeats):
                norm.update(obs)
            return (time.perf_counter() - start) / repeats * 1e6, norm
        side = torch.cuda.Stream()
        side.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(side):
            norm.update(obs)  # warm-up outside the capture
        torch.cuda.current_stream().wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            for _ in range(repeats):
                norm.update(obs)
        graph.replay()  # the first replay loads the graph
        torch.cuda.synchronize()
        start = time.perf_counter()
        graph.replay()
        torch.cuda.synchronize()
        return (time.perf_counter() - start) / repeats * 1e6, norm


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("spec")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--num-envs", default="16384", help="comma-separated env counts")
    parser.add_argument("--repeats", type=int, default=50, help="updates timed (a rollout's acts)")
    args = parser.parse_args()
    spec = load_spec(args.spec)
    gen = torch.Generator(device=args.device).manual_seed(0)
    for n in (int(v) for v in args.num_envs.split(",")):
        low, high = make_learners(spec, n, args.device)
        for name, ppo in (("low", low), ("high", high)):
            if ppo is None or ppo.obs_normalizer is None:
                continue
            obs = torch.randn(n, ppo.storage.obs_dim, generator=gen, device=args.device) * 3 + 1
            current_us, a = time_update(obs, args.repeats, candidate=False)
            matmul_us, b = time_update(obs, args.repeats, candidate=True)
            diff = max(((u - v).abs() / v.abs().clamp_min(1e-300)).max().item() for u, v in zip(a.stats(), b.stats()))
            row = dict(learner=name, num_envs=n, obs_dim=obs.shape[1], device=str(obs.device), repeats=args.repeats)
            row |= dict(current_us=round(current_us, 1), matmul_us=round(matmul_us, 1))
            print(json.dumps(row | dict(speedup=round(current_us / matmul_us, 2), max_rel_diff=diff)), flush=True)


if __name__ == "__main__":
    main()
