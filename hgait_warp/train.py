"""A training run: its folder, checkpoints, signals, logs and the exported controller.

Run folder layout::

    RUN/spec.yaml                 the resolved spec (every default written out)
    RUN/metrics.jsonl             one line of scalars per iteration
    RUN/tensorboard/              TensorBoard events
    RUN/checkpoints/latest.pt     the last complete checkpoint (atomic), plus model_<it>.pt
    RUN/controller.pt             the exported TorchScript controller (at the end)
    RUN/provenance.json           spec hash, commit, device, wall time, env steps
"""

from __future__ import annotations

import json
import platform
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from rich.console import Console

from gaitspec import GaitSpec
from gaitspec.io import load_spec, save_spec
from hgait_warp.checkpoint import CheckpointError


class RunDirExists(Exception):
    """The run folder exists and neither --resume nor --force was given."""


class Interrupted(Exception):
    """Training stopped by SIGINT or SIGTERM after saving a checkpoint."""

    def __init__(self, signum: int, checkpoint: Path):
        super().__init__(f"stopped by {signal.Signals(signum).name}; checkpoint saved to {checkpoint}")
        self.signum = signum
        self.checkpoint = checkpoint


@dataclass
class TrainResult:
    run_dir: Path
    iterations: int
    env_steps: int
    wall_time: float
    controller: Path | None


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)  # fmt: skip
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def device_name(device: str) -> str:
    if device.startswith("cuda") and torch.cuda.is_available():
        return torch.cuda.get_device_name(torch.device(device))
    return f"cpu ({platform.processor() or platform.machine()})"


def prepare_run_dir(run_dir: Path, spec: GaitSpec, resume: bool, force: bool) -> GaitSpec:
    """Create (or reopen, for --resume) the run folder; return the spec the run trains."""
    run_dir = Path(run_dir)
    if resume:
        saved = run_dir / "spec.yaml"
        if not (run_dir / "checkpoints" / "latest.pt").exists():
            raise CheckpointError(f"{run_dir}: no checkpoints/latest.pt to resume from")
        run_spec = load_spec(saved)
        if run_spec.compat_hash() != spec.compat_hash():
            raise CheckpointError(
                f"{run_dir}: the run was trained with another spec than the one given; "
                f"resume with {saved} (or the same spec file)"
            )
        # The budget (iterations, envs) may change on resume; the experiment may not.
        return run_spec.model_copy(update={"train": spec.train})
    if run_dir.exists() and any(run_dir.iterdir()):
        if not force:
            raise RunDirExists(f"{run_dir}: run folder exists; pass --resume to continue it or --force to overwrite")
    (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    save_spec(spec, run_dir / "spec.yaml")
    return spec


def train(spec: GaitSpec, run_dir: Path, device: str = "cpu", resume: bool = False, force: bool = False,
          console: Console | None = None, tensorboard: bool = True, export: bool = True,
          max_time: float | None = None) -> TrainResult:  # fmt: skip
    """Train ``spec`` into ``run_dir`` until ``spec.train.iterations`` (or ``max_time`` seconds of
    training, whichever comes first); a checkpoint and the exported controller end every run."""
    # Heavy imports here: Warp compiles kernels on first use.
    from hgait_warp.env import GaitEnv
    from hgait_warp.export import export_controller
    from hgait_warp.logger import TrainLogger
    from hgait_warp.runner import Runner

    console = console or Console()
    run_dir = Path(run_dir)
    spec = prepare_run_dir(run_dir, spec, resume, force)
    torch.manual_seed(spec.seed)
    env = GaitEnv(spec, spec.train.num_envs, device=device, seed=spec.seed)
    runner = Runner(spec, env)
    latest = run_dir / "checkpoints" / "latest.pt"
    if resume:
        runner.load(latest)
        console.print(f"resumed {run_dir} at iteration {runner.iteration}")

    def checkpoint() -> Path:
        runner.save(latest)
        return latest

    stop: list[int] = []
    previous = {s: signal.signal(s, lambda signum, _frame: stop.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    logger = TrainLogger(run_dir, spec.train.iterations, console=console, tensorboard=tensorboard)
    start = time.perf_counter()
    try:
        while runner.iteration < spec.train.iterations:
            logger(runner.step())
            if runner.iteration % spec.train.checkpoint_every == 0:
                checkpoint()
                runner.save(run_dir / "checkpoints" / f"model_{runner.iteration:06d}.pt")
            if stop:
                raise Interrupted(stop[0], checkpoint())
            if max_time is not None and time.perf_counter() - start >= max_time:
                console.print(f"time limit of {max_time:.0f} s reached at iteration {runner.iteration}")
                break
        checkpoint()
    finally:
        logger.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    wall = time.perf_counter() - start
    controller = None
    if export:
        controller = export_controller(runner, run_dir / "controller.pt")
    provenance = {
        "spec": spec.name,
        "spec_hash": spec.hash(),
        "commit": git_commit(),
        "device": device_name(device),
        "num_envs": spec.train.num_envs,
        "iterations": runner.iteration,
        "env_steps": runner.env_steps,
        "wall_time_s": round(wall, 1),
        "torch": torch.__version__,
    }
    (run_dir / "provenance.json").write_text(json.dumps(provenance, indent=2) + "\n")
    return TrainResult(run_dir, runner.iteration, runner.env_steps, wall, controller)
