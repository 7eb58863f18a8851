"""Running observation normalisation (rsl_rl's EmpiricalNormalization, with a parallel Welford/Chan update).

forward(x) = clip((x - mean) / (std + eps), -clip, clip), std = sqrt(population variance).

Statistics are kept in float64 buffers (so they travel with ``state_dict``) as two parts:
``base`` = statistics agreed by all ranks at the last ``all_reduce_stats`` (empty until the first sync,
so on one GPU), and ``pending`` = what this process has seen since. The statistics in use are
base (+) pending, so a single process behaves exactly like a plain running normaliser, and a sync never
counts a sample twice.
Rows with any non-finite entry are ignored by ``update`` (a diverged world cannot poison the statistics).
Nothing here synchronises with the host.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.distributed as dist
from torch import Tensor, nn

Stats = tuple[Tensor, Tensor, Tensor]  # (count, mean, M2), float64


def combine(a: Stats, b: Stats) -> Stats:
    """Chan et al.'s parallel combination of two (count, mean, M2) summaries."""
    n_a, mean_a, m2_a = a
    n_b, mean_b, m2_b = b
    n = n_a + n_b
    safe_n = n.clamp_min(1.0)
    delta = mean_b - mean_a
    mean = mean_a + delta * (n_b / safe_n)
    m2 = m2_a + m2_b + delta.square() * (n_a * n_b / safe_n)
    return n, mean, m2


def batch_stats(x: Tensor, mask: Tensor) -> Stats:
    """(count, mean, M2) over the rows of x [B, *shape] where the bool mask [B] is true, in float64."""
    m = mask.reshape(-1, *([1] * (x.dim() - 1)))
    x = torch.where(m, x, 0.0).to(torch.float64)  # masked rows may hold NaN/inf; 0 * NaN would still be NaN
    n = mask.sum(dtype=torch.float64)
    mean = x.sum(0) / n.clamp_min(1.0)
    m2 = torch.where(m, x - mean, 0.0).square().sum(0)
    return n, mean, m2


class EmpiricalNormalization(nn.Module):
    def __init__(self, shape: int | Sequence[int], eps: float = 1e-2, clip: float = 5.0):
        super().__init__()
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        self.shape, self.eps, self.clip = shape, float(eps), float(clip)
        f64 = dict(dtype=torch.float64)
        for part in ("base", "pending"):
            self.register_buffer(f"{part}_count", torch.zeros((), **f64))
            self.register_buffer(f"{part}_mean", torch.zeros(shape, **f64))
            self.register_buffer(f"{part}_m2", torch.zeros(shape, **f64))
        # float32 copies used by forward (recomputed after every update and sync)
        self.register_buffer("_mean", torch.zeros(shape))
        self.register_buffer("_std", torch.ones(shape))
        self._synced = False  # host-side: base is empty until the first sync (saves a combine per update)

    # ---------------------------------------------------------------- statistics
    def _base(self) -> Stats:
        return self.base_count, self.base_mean, self.base_m2

    def _pending(self) -> Stats:
        return self.pending_count, self.pending_mean, self.pending_m2

    def stats(self) -> Stats:
        """(count, mean, M2) of everything seen (all ranks up to the last sync, plus this rank since)."""
        return combine(self._base(), self._pending()) if self._synced else self._pending()

    @property
    def count(self) -> Tensor:
        return self.stats()[0]

    @property
    def mean(self) -> Tensor:
        return self.stats()[1]

    @property
    def var(self) -> Tensor:
        """Population variance (numpy's ddof=0); 1 before any sample."""
        n, _, m2 = self.stats()
        return torch.where(n > 0, m2 / n.clamp_min(1.0), 1.0)

    @property
    def std(self) -> Tensor:
        return self.var.sqrt()

    def _refresh(self) -> None:
        n, mean, m2 = self.stats()
        self._mean.copy_(mean)
        self._std.copy_(torch.where(n > 0, m2 / n.clamp_min(1.0), 1.0).sqrt())

    # ---------------------------------------------------------------- use
    def applied(self) -> tuple[Tensor, Tensor]:
        """The mean and std ``forward`` uses (the statistics as of the last refresh)."""
        return self._mean, self._std

    def forward(self, x: Tensor) -> Tensor:
        return ((x - self._mean) / (self._std + self.eps)).clamp(-self.clip, self.clip)

    @torch.no_grad()
    def update(self, x: Tensor, mask: Tensor | None = None, refresh: bool = True) -> None:
        """Add the rows of x [B, *shape] (those with mask true, if given; never non-finite rows).
        ``refresh=False``: forward keeps normalising with the statistics it had until ``refresh()``
        (rsl_rl's timing: one set of statistics for a whole rollout, updated after it)."""
        finite = torch.isfinite(x).reshape(x.shape[0], -1).all(-1)
        if mask is not None:
            finite = finite & (mask.reshape(-1) > 0)
        n, mean, m2 = combine(self._pending(), batch_stats(x, finite))
        self.pending_count.copy_(n)
        self.pending_mean.copy_(mean)
        self.pending_m2.copy_(m2)
        if refresh:
            self._refresh()

    @torch.no_grad()
    def refresh(self) -> None:
        """Let forward use every sample taken in so far (after ``update(..., refresh=False)``)."""
        self._refresh()

    @torch.no_grad()
    def all_reduce_stats(self, group=None) -> None:
        """Merge every rank's pending samples into the shared base statistics (no-op without torch.distributed).

        Two all-reduces: the total count and mean first, then M2 about that mean (numerically stable).
        Afterwards every rank holds identical statistics, and pending is empty.
        """
        if not (dist.is_available() and dist.is_initialized()):
            return
        n, mean, m2 = self._pending()
        first = torch.cat([n.reshape(1), (n * mean).reshape(-1)])
        dist.all_reduce(first, op=dist.ReduceOp.SUM, group=group)
        n_all = first[0]
        mean_all = (first[1:] / n_all.clamp_min(1.0)).reshape(self.shape)
        second = m2 + n * (mean - mean_all).square()
        dist.all_reduce(second, op=dist.ReduceOp.SUM, group=group)
        n, mean, m2 = combine(self._base(), (n_all, mean_all, second))
        self.base_count.copy_(n)
        self.base_mean.copy_(mean)
        self.base_m2.copy_(m2)
        for t in self._pending():
            t.zero_()
        self._synced = True
        self._refresh()

    def get_extra_state(self) -> dict:
        return {"synced": self._synced}

    def set_extra_state(self, state: dict) -> None:
        self._synced = bool(state.get("synced", True))
