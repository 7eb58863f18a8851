"""Training logs: a live console table, TensorBoard scalars and a JSON-lines metrics file."""

from __future__ import annotations

import json
from pathlib import Path

from rich.console import Console
from rich.live import Live
from rich.table import Table

from hgait_warp.runner import IterationStats


class TrainLogger:
    def __init__(self, run_dir: Path, total_iterations: int, console: Console | None = None, tensorboard=True):
        self.run_dir = Path(run_dir)
        self.total = total_iterations
        self.console = console or Console()
        self.metrics = open(self.run_dir / "metrics.jsonl", "a", buffering=1)
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(log_dir=str(self.run_dir / "tensorboard"))
        self.live = Live(console=self.console, auto_refresh=False) if self.console.is_terminal else None
        if self.live is not None:
            self.live.start()

    def __call__(self, s: IterationStats) -> None:
        scalars = s.scalars()
        self.metrics.write(json.dumps({"iteration": s.iteration, "env_steps": s.env_steps, **scalars}) + "\n")
        if self.writer is not None:
            for key, value in scalars.items():
                self.writer.add_scalar(key, value, s.iteration)
        if self.live is not None:
            self.live.update(self.table(s), refresh=True)
        else:
            self.console.print(self.line(s), highlight=False)

    def line(self, s: IterationStats) -> str:
        gaits = " ".join(f"{k}={v:.2f}" for k, v in s.gait_share.items())
        return (
            f"it {s.iteration:>5}/{self.total}  {s.steps_per_s:>10,.0f} steps/s  reward {s.reward:+.4f}  "
            f"return {s.episode_reward:+8.3f}  len {s.episode_length:5.2f}s  |v-v*| {s.tracking_error:.3f}  "
            f"k_c {s.cost_scale:.3f}  falls {s.falls:.4f}  {gaits}"
            + (f"  diverged {s.diverged}" if s.diverged else "")
        )

    def table(self, s: IterationStats) -> Table:
        table = Table(title=f"hgait · iteration {s.iteration}/{self.total} · {s.env_steps:,} env steps")
        table.add_column("quantity")
        table.add_column("value", justify="right")
        rows = [
            ("env steps/s", f"{s.steps_per_s:,.0f}"),
            ("mean reward / step", f"{s.reward:+.5f}"),
            ("episode return", f"{s.episode_reward:+.3f}"),
            ("episode length (s)", f"{s.episode_length:.2f}"),
            ("tracking error |v−v*| (m/s)", f"{s.tracking_error:.3f}"),
            ("cost scale k_c", f"{s.cost_scale:.4f}"),
            ("falls / env step", f"{s.falls:.5f}"),
            ("diverged worlds", str(s.diverged)),
        ]
        rows += [(f"gait share: {k}", f"{v:.2f}") for k, v in s.gait_share.items()]
        rows += [(name, f"{v:+.4f}") for name, v in s.terms.items()]
        rows += [(f"low {k}", f"{v:.4g}") for k, v in s.low.items()]
        rows += [(f"high {k}", f"{v:.4g}") for k, v in s.high.items()]
        for row in rows:
            table.add_row(*row)
        return table

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()
        if self.writer is not None:
            self.writer.close()
        self.metrics.close()
