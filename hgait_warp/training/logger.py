"""Training logs: a live console display, TensorBoard scalars, optional Weights & Biases, and a
JSON-lines metrics file.

On a terminal the display is a progress bar (iterations, elapsed, ETA) over a compact table of
(quantity, value) pairs laid out in as many columns as the width holds and cut to the terminal's
height, the run's headline numbers and the high level first. Anywhere else (a log file, a pipe) it
is one full line per iteration, never wrapped.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from rich.console import Console, Group
from rich.live import Live
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from hgait_warp.training.iteration_stats import IterationStats

CELL_WIDTH = 34  # one (quantity, value) pair with its padding
CHROME_ROWS = 5  # progress bar, table title and its blank lines, and a margin for the shell prompt


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60:02d}:{rest % 60:02d}"


class TrainLogger:
    def __init__(
        self,
        run_dir: Path,
        total_iterations: int,
        console: Console | None = None,
        tensorboard=True,
        wandb: dict | None = None,
    ):
        """``wandb``: keyword arguments of ``wandb.init`` (project, name, config, mode ...) to log the
        same scalars to Weights & Biases (the optional ``wandb`` extra); None: no W&B."""
        self.run_dir = Path(run_dir)
        self.total = total_iterations
        self.console = console or Console()
        self.metrics = open(self.run_dir / "metrics.jsonl", "a", buffering=1)
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(log_dir=str(self.run_dir / "tensorboard"))
        self.wandb_run = None
        if wandb is not None:
            self.wandb_run = _wandb_init(self.run_dir, wandb)
        self.start = time.perf_counter()
        self.first: int | None = None  # the first iteration logged by this process (a resume starts later)
        self.progress = Progress(
            TextColumn("[bold]hgait"),
            BarColumn(bar_width=None),
            MofNCompleteColumn(),
            TextColumn("it ·"),
            TimeElapsedColumn(),
            TextColumn("elapsed · ETA"),
            TimeRemainingColumn(),
            console=self.console,
            auto_refresh=False,
            expand=True,
        )
        self.task = self.progress.add_task("train", total=total_iterations)
        self.live = Live(console=self.console, auto_refresh=False) if self.console.is_terminal else None
        if self.live is not None:
            self.live.start()

    def __call__(self, s: IterationStats) -> None:
        scalars = s.scalars()
        self.metrics.write(json.dumps({"iteration": s.iteration, "env_steps": s.env_steps, **scalars}) + "\n")
        if self.writer is not None:
            for key, value in scalars.items():
                self.writer.add_scalar(key, value, s.iteration)
        if self.wandb_run is not None:
            self.wandb_run.log({**scalars, "env_steps": s.env_steps}, step=s.iteration, commit=True)
        if self.first is None:
            self.first = s.iteration - 1
            self.progress.reset(self.task, total=self.total, completed=self.first)
        self.progress.update(self.task, completed=s.iteration)
        if self.live is not None:
            self.live.update(self.display(s), refresh=True)
        else:
            self.console.print(self.line(s), highlight=False, soft_wrap=True)

    # ------------------------------------------------------------------ what is shown
    def timing(self, iteration: int) -> tuple[float, float]:
        """(elapsed s, remaining s) of this process's run, from its mean pace since its first iteration."""
        elapsed = time.perf_counter() - self.start
        done = iteration - (self.first if self.first is not None else 0)
        remaining = elapsed / done * (self.total - iteration) if done > 0 else math.nan
        return elapsed, remaining

    def line(self, s: IterationStats) -> str:
        gaits = " ".join(f"{k}={v:.2f}" for k, v in s.gait_share.items())
        elapsed, remaining = self.timing(s.iteration)
        high = "".join(f"  high {k} {v:.4g}" for k, v in list(s.high.items())[:3])
        return (
            f"it {s.iteration:>5}/{self.total}  {_clock(elapsed)} elapsed  ETA {_clock(remaining)}  "
            f"{s.steps_per_s:>10,.0f} steps/s  reward {s.reward:+.4f}  "
            f"return {s.episode_reward:+8.3f}  len {s.episode_length:5.2f}s  |v-v*| {s.tracking_error:.3f}  "
            f"k_c {s.cost_scale:.3f}  falls {s.falls:.4f}  {gaits}"
            + (f"  diverged {s.diverged}" if s.diverged else "")
            + high
        )

    def rows(self, s: IterationStats) -> list[tuple[str, str]]:
        """Every (quantity, value), most wanted first: headline, gaits, the high level, the low level, costs."""
        rows = [
            ("env steps/s", f"{s.steps_per_s:,.0f}"),
            ("reward / step", f"{s.reward:+.5f}"),
            ("episode return", f"{s.episode_reward:+.3f}"),
            ("episode length s", f"{s.episode_length:.2f}"),
            ("|v−v*| m/s", f"{s.tracking_error:.3f}"),
            ("cost scale k_c", f"{s.cost_scale:.4f}"),
            ("falls / env step", f"{s.falls:.5f}"),
            ("diverged worlds", str(s.diverged)),
        ]
        rows += [(f"gait {k}", f"{v:.2f}") for k, v in s.gait_share.items()]
        rows += [(f"high {k}", f"{v:.4g}") for k, v in s.high.items()]
        rows += [(f"low {k}", f"{v:.4g}") for k, v in s.low.items()]
        rows += [(name, f"{v:+.4f}") for name, v in s.terms.items()]
        return rows

    def table(self, s: IterationStats, width: int | None = None, height: int | None = None) -> Table:
        """The rows in ``width // CELL_WIDTH`` column pairs, cut to ``height - CHROME_ROWS`` lines
        (the console's size by default); a last cell says how many did not fit."""
        width = width or self.console.width
        height = height or self.console.height
        cols = max(1, width // CELL_WIDTH)
        lines = max(1, height - CHROME_ROWS)
        rows = self.rows(s)
        if math.ceil(len(rows) / cols) > lines:
            keep = lines * cols - 1
            rows = rows[:keep] + [(f"+{len(rows) - keep} more", "metrics.jsonl")]
        table = Table(
            title=f"iteration {s.iteration}/{self.total} · {s.env_steps:,} env steps",
            box=None,
            show_header=False,
            padding=(0, 1),
            expand=False,
        )
        for _ in range(cols):
            table.add_column(style="dim", no_wrap=True)
            table.add_column(justify="right", no_wrap=True)
        per_col = math.ceil(len(rows) / cols)
        for r in range(per_col):  # column-major: each column reads top to bottom
            cells: list[str] = []
            for c in range(cols):
                i = c * per_col + r
                cells += list(rows[i]) if i < len(rows) else ["", ""]
            table.add_row(*cells)
        return table

    def display(self, s: IterationStats) -> Group:
        return Group(self.progress, self.table(s))

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()
        if self.writer is not None:
            self.writer.close()
        if self.wandb_run is not None:
            self.wandb_run.finish()
        self.metrics.close()


def _wandb_init(run_dir: Path, options: dict):
    try:
        import wandb
    except ImportError:
        raise RuntimeError("--logger wandb needs the wandb package: pip install 'hgait[wandb]'") from None
    return wandb.init(dir=str(run_dir), **{"name": run_dir.name, **options})
