"""Time the observation normaliser's per-act update (issue 21's act path) as it is and with a candidate, at a
spec's observation sizes, on any torch device: its two column sums as float64 matrix products (``matmul``), or
the whole update as two Warp kernels (``warp``: the finite-row mask, then one block per column for the sum, the
M2 about the mean, the Chan merge and the float32 refresh).

    python tools/bench_normalizer.py specs/multigait.yaml --device cuda --num-envs 4096,16384,65536 --candidate warp

A GPU profile of a graphed rollout puts torch's column reduction (reduce_kernel over [envs, obs] float64)
among the costliest kernels outside physics; a reduction over the rows of a narrow matrix is a known weak
case of torch's reduce kernels, and a product with a row of ones the usual way round. The candidate gives
the same mean and an M2 equal to float64 rounding, so it is kept here, not in ``ppo/normalizer.py``, until
a GPU says whether it pays (BENCHMARKS.md); the H100 killed ``matmul`` (the reduction's launches, not its
arithmetic, cost the time), hence ``warp``, which replaces ≈ 40 torch ops by two launches. Prints one JSON line
per learner and env count: µs per update (the mean over ``--repeats`` updates, replayed as one CUDA graph on a
GPU) both ways, and the largest relative difference of the candidate's statistics.
"""

from __future__ import annotations

import argparse
import json
import time
from unittest import mock

import torch
import warp as wp

from gaitspec.io import load_spec
from hgait_warp.ppo import normalizer
from hgait_warp.ppo.normalizer import EmpiricalNormalization
from hgait_warp.sim.device import capture_graph, use_shared_stream
from hgait_warp.sim.warp_log import apply as quiet_warp
from hgait_warp.training.learners import make_learners

quiet_warp(wp, verbose=False)  # Warp's greeting off stdout, which is the JSON lines


def batch_stats_matmul(x: torch.Tensor, mask: torch.Tensor) -> normalizer.Stats:
    """normalizer.batch_stats with the column sums as (1 x B) @ (B x D) float64 products."""
    m = mask.reshape(-1, *([1] * (x.dim() - 1)))
    x = torch.where(m, x, 0.0).to(torch.float64)  # masked rows may hold NaN/inf
    rows = m.reshape(1, -1).to(torch.float64)  # 1 for a counted row
    n = rows.sum()
    mean = (rows @ x.reshape(x.shape[0], -1)).reshape(x.shape[1:]) / n.clamp_min(1.0)
    m2 = (rows @ (x - mean).square().reshape(x.shape[0], -1)).reshape(x.shape[1:])
    return n, mean, m2


@wp.kernel
def finite_rows(
    x_in: wp.array2d(dtype=wp.float32), mask_in: wp.array(dtype=wp.float32), ok_out: wp.array(dtype=wp.float64)
):
    # 1 for a row that counts (mask > 0, every entry finite), else 0
    i = wp.tid()
    ok = mask_in[i] > 0.0
    for j in range(x_in.shape[1]):
        if not wp.isfinite(x_in[i, j]):
            ok = False
    ok_out[i] = wp.where(ok, wp.float64(1.0), wp.float64(0.0))


@wp.kernel
def merge_column(
    x_in: wp.array2d(dtype=wp.float32),
    ok_in: wp.array(dtype=wp.float64),
    count_in: wp.array(dtype=wp.float64),
    mean_io: wp.array(dtype=wp.float64),
    m2_io: wp.array(dtype=wp.float64),
    count_out: wp.array(dtype=wp.float64),
    mean32_out: wp.array(dtype=wp.float32),
    std32_out: wp.array(dtype=wp.float32),
):
    # one block per column: the batch's count, mean and M2 about it (two passes, as batch_stats), merged into
    # the pending statistics (normalizer.combine) and refreshed into forward's float32 mean and std
    col, lane = wp.tid()
    s = wp.float64(0.0)
    c = wp.float64(0.0)
    i = lane
    while i < x_in.shape[0]:
        if ok_in[i] > wp.float64(0.0):
            s += wp.float64(x_in[i, col])
            c += wp.float64(1.0)
        i += wp.block_dim()
    n_b = wp.tile_sum(wp.tile(c))[0]
    mean_b = wp.tile_sum(wp.tile(s))[0] / wp.max(n_b, wp.float64(1.0))
    q = wp.float64(0.0)
    i = lane
    while i < x_in.shape[0]:
        if ok_in[i] > wp.float64(0.0):
            d = wp.float64(x_in[i, col]) - mean_b
            q += d * d
        i += wp.block_dim()
    m2_b = wp.tile_sum(wp.tile(q))[0]
    if lane == 0:
        n_a = count_in[0]
        n = n_a + n_b
        safe_n = wp.max(n, wp.float64(1.0))
        delta = mean_b - mean_io[col]
        mean = mean_io[col] + delta * (n_b / safe_n)
        m2 = m2_io[col] + m2_b + delta * delta * (n_a * n_b / safe_n)
        mean_io[col] = mean
        m2_io[col] = m2
        count_out[col] = n
        mean32_out[col] = wp.float32(mean)
        std32_out[col] = wp.where(n > wp.float64(0.0), wp.float32(wp.sqrt(m2 / safe_n)), wp.float32(1.0))


def warp_update(norm: EmpiricalNormalization, x: torch.Tensor, mask=None, refresh: bool = True) -> None:
    """``EmpiricalNormalization.update`` (one process, never synced, refreshed) as two Warp launches."""
    assert not norm._synced and refresh and x.dim() == 2
    wp.init()
    rows, cols = x.shape
    scratch = getattr(norm, "_warp_scratch", None)
    if scratch is None:  # per-normaliser buffers, made before any capture
        f64 = dict(dtype=torch.float64, device=x.device)
        scratch = norm._warp_scratch = (
            torch.empty(rows, **f64),
            torch.empty(cols, **f64),
            torch.ones(rows, device=x.device),
        )
    ok, counts, ones = scratch
    m = ones if mask is None else mask.reshape(-1).float()
    device = wp.device_from_torch(x.device)
    wp.launch(
        finite_rows, dim=rows, inputs=[wp.from_torch(x), wp.from_torch(m)], outputs=[wp.from_torch(ok)], device=device
    )
    wp.launch_tiled(
        merge_column,
        dim=[cols],
        inputs=[wp.from_torch(x), wp.from_torch(ok), wp.from_torch(norm.pending_count.view(1))],
        outputs=[
            wp.from_torch(norm.pending_mean),
            wp.from_torch(norm.pending_m2),
            wp.from_torch(counts),
            wp.from_torch(norm._mean),
            wp.from_torch(norm._std),
        ],
        block_dim=256,
        device=device,
    )
    norm.pending_count.copy_(counts[0])


def time_update(obs: torch.Tensor, repeats: int, candidate: str | None) -> tuple[float, EmpiricalNormalization]:
    """µs per ``update(obs)`` of a fresh normaliser, and the normaliser after the timed updates."""
    norm = EmpiricalNormalization(obs.shape[1]).to(obs.device)
    stats = batch_stats_matmul if candidate == "matmul" else normalizer.batch_stats
    update = (lambda *a, **k: warp_update(norm, *a, **k)) if candidate == "warp" else norm.update
    with mock.patch.object(normalizer, "batch_stats", stats), mock.patch.object(norm, "update", update):
        if obs.device.type != "cuda":
            norm.update(obs)  # warm-up
            start = time.perf_counter()
            for _ in range(repeats):
                norm.update(obs)
            return (time.perf_counter() - start) / repeats * 1e6, norm
        norm.update(obs)  # warm-up outside the capture (loads the Warp modules)

        def updates() -> None:
            for _ in range(repeats):
                norm.update(obs)

        graph, _ = capture_graph(str(obs.device), updates)  # torch ops and Warp launches on one stream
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
    parser.add_argument("--candidate", choices=("matmul", "warp"), default="warp")
    args = parser.parse_args()
    spec = load_spec(args.spec)
    wp.init()
    if args.device.startswith("cuda"):
        args.device = "cuda:0" if args.device == "cuda" else args.device
        use_shared_stream(args.device)
    gen = torch.Generator(device=args.device).manual_seed(0)
    for n in (int(v) for v in args.num_envs.split(",")):
        low, high = make_learners(spec, n, args.device)
        for name, ppo in (("low", low), ("high", high)):
            if ppo is None or ppo.obs_normalizer is None:
                continue
            obs = torch.randn(n, ppo.storage.obs_dim, generator=gen, device=args.device) * 3 + 1
            current_us, a = time_update(obs, args.repeats, candidate=None)
            candidate_us, b = time_update(obs, args.repeats, candidate=args.candidate)
            pairs = [*zip(a.stats(), b.stats()), *zip(a.applied(), b.applied())]
            diff = max(((u - v).abs() / v.abs().clamp_min(1e-300)).max().item() for u, v in pairs)
            row = dict(learner=name, num_envs=n, obs_dim=obs.shape[1], device=str(obs.device), repeats=args.repeats)
            row |= dict(current_us=round(current_us, 1), candidate=args.candidate, candidate_us=round(candidate_us, 1))
            print(json.dumps(row | dict(speedup=round(current_us / candidate_us, 2), max_rel_diff=diff)), flush=True)


if __name__ == "__main__":
    main()
