"""PPO across ranks (torch.distributed): the minibatch statistics of the union, and the gradient average."""

from __future__ import annotations

from collections.abc import Iterable

import torch
import torch.distributed as dist
from torch import Tensor


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def union_batch_stats(kl: Tensor, advantages: Tensor, valid: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Over the union of all ranks' minibatches, in one all-reduce (float64): the mean KL, the advantages'
    mean and unbiased std (valid samples), and this rank's weight = world * its valid count / the total.

    Scaling a rank's loss (a mean over its own valid samples) by its weight makes the average of the ranks'
    gradients the gradient of the mean over all valid samples, as one process on the union would take it.
    """
    w = valid.to(torch.float64)
    a = advantages.to(torch.float64)
    local = torch.stack(
        [w.sum(), torch.where(w > 0, kl.to(torch.float64) * w, 0.0).sum(), (w * a).sum(), (w * a * a).sum()]
    )
    total = local.clone()
    dist.all_reduce(total, op=dist.ReduceOp.SUM)
    n, kl_sum, a_sum, a2_sum = total
    safe_n = n.clamp_min(1e-8)
    mean = a_sum / safe_n
    var = ((a2_sum - n * mean * mean) / (n - 1.0).clamp_min(1.0)).clamp_min(0.0)
    weight = dist.get_world_size() * local[0] / safe_n
    dtype = advantages.dtype
    return (kl_sum / safe_n).to(dtype), mean.to(dtype), var.sqrt().to(dtype), weight.to(dtype)


def all_reduce_grads(params: Iterable[Tensor]) -> None:
    """A ready ``grad_reducer`` for torch.distributed: average the gradients over all ranks (one all-reduce)."""
    if not is_distributed():
        return
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    flat /= dist.get_world_size()
    offset = 0
    for g in grads:
        g.copy_(flat[offset : offset + g.numel()].view_as(g))
        offset += g.numel()
