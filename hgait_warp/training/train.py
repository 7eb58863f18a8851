"""A training run: its folder, checkpoints, signals, logs and the exported controller.

Run folder layout::

    RUN/spec.yaml                 the resolved spec (every default written out)
    RUN/metrics.jsonl             one line of scalars per iteration
    RUN/tensorboard/              TensorBoard events
    RUN/checkpoints/latest.pt     the last complete checkpoint (atomic), plus model_<it>.pt
    RUN/controller.pt             the exported TorchScript controller (at the end)
    RUN/provenance.json           spec hash, commit, device, wall time, env steps

Multi-GPU (torch.distributed, see distributed.py): every rank calls ``train``; rank 0 alone touches the
run folder and prints, and every rank stops at the same iteration.
"""

from __future__ import annotations

import json
import math
import shutil
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from pydantic import ValidationError
from rich.console import Console

from gaitspec import GaitSpec
from gaitspec.io import SpecError, error_messages, load_spec, save_spec
from gaitspec.learning import Train
from hgait_warp.provenance import device_name, git_commit, process_age
from hgait_warp.training import distributed as hd
from hgait_warp.training.checkpoint import (
    CheckpointError,
    atomic_write_bytes,
    load_checkpoint,
    save_checkpoint,
)
from hgait_warp.training.run_lock import RunFolderLocked, RunLock

RUN_FILES = ("spec.yaml", "metrics.jsonl", "controller.pt", "provenance.json")
RUN_FOLDERS = ("checkpoints", "tensorboard")


class RunDirExists(Exception):
    """The run folder exists and neither --resume nor --force was given."""


class RunDirLocked(RunDirExists):
    """Another process is writing the run folder (one writer per folder: run_lock.py)."""


def _lock(run_dir: Path) -> RunLock:
    try:
        return RunLock(run_dir)
    except RunFolderLocked as exc:
        raise RunDirLocked(str(exc)) from None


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


def prepare_run_dir(run_dir: Path, spec: GaitSpec, resume: bool, force: bool) -> tuple[GaitSpec, RunLock]:
    """Create (or reopen, for --resume) the run folder and lock it (``RunDirLocked`` while another process
    writes it); return the spec the run trains and the lock. Nothing in the folder changes before every
    check has passed."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirExists(f"{run_dir}: exists and is not a folder; give a run folder")
    if resume:
        saved = run_dir / "spec.yaml"
        if not (run_dir / "checkpoints" / "latest.pt").exists():
            raise CheckpointError(f"{run_dir}: no checkpoints/latest.pt to resume from")
        try:
            run_spec = load_spec(saved)
        except SpecError as exc:
            raise CheckpointError(f"{run_dir}: the run's spec.yaml is missing or invalid\n{exc}") from None
        if run_spec.compat_hash() != spec.compat_hash():
            raise CheckpointError(
                f"{run_dir}: the run was trained with another spec than the one given; "
                f"resume with {saved} (or the same spec file)"
            )
        # A corrupt or foreign checkpoint is reported now, before the (slow) env is built.
        payload = load_checkpoint(run_dir / "checkpoints" / "latest.pt")
        if payload.get("compat_hash") != run_spec.compat_hash():
            raise CheckpointError(
                f"{run_dir}: checkpoints/latest.pt was trained with another spec than the run's spec.yaml"
            )
        lock = _lock(run_dir)
        # A kill -9 during a checkpoint write leaves its temp file behind (latest.pt is intact).
        for stale in (run_dir / "checkpoints").glob(".*.tmp"):
            stale.unlink(missing_ok=True)
        # The budget (iterations, envs) may change on resume; the experiment may not.
        return run_spec.model_copy(update={"train": spec.train}), lock
    if run_dir.exists() and any(run_dir.iterdir()):
        if not force:
            if (run_dir / "checkpoints" / "latest.pt").is_file():
                raise RunDirExists(
                    f"{run_dir}: run folder exists; pass --resume to continue it or --force to overwrite"
                )
            raise RunDirExists(
                f"{run_dir}: folder exists and holds no checkpoint to resume; pass --force to "
                "start a run in it (hgait's own files there are replaced) or choose another --out"
            )
        lock = _lock(run_dir)
        # --force starts a new run: the old run's files go, or its metrics would be appended to and its
        # later model_<it>.pt would outlive it. Only hgait's own files: nothing else in the folder.
        for name in RUN_FILES:
            (run_dir / name).unlink(missing_ok=True)
        for name in RUN_FOLDERS:
            shutil.rmtree(run_dir / name, ignore_errors=True)
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        lock = _lock(run_dir)
    try:
        (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        save_spec(spec, run_dir / "spec.yaml")
    except BaseException:
        lock.release()
        raise
    return spec, lock


@dataclass
class _Progress:
    trained: bool = False  # an iteration finished (its metrics are logged)
    saved: bool = False  # a checkpoint was written


def _remove_unstarted(run_dir: Path) -> None:
    """A new run stopped before its first iteration has nothing to resume or to look at: its files go,
    and so does the folder if nothing else is in it (a folder that says --resume and cannot be resumed
    misleads)."""
    for name in RUN_FILES:
        (run_dir / name).unlink(missing_ok=True)
    for name in RUN_FOLDERS:
        shutil.rmtree(run_dir / name, ignore_errors=True)
    try:
        run_dir.rmdir()
    except OSError:
        pass  # the user's own files are in it


def with_budget(spec: GaitSpec, base: Train | None = None, seed: int | None = None, **budget: int | None) -> GaitSpec:
    """``spec`` with ``train`` = ``base`` (default: the spec's own) with the fields given (not None)
    replaced, and ``seed`` if given, validated as the spec validates them (ValueError naming the field)."""
    given = {k: v for k, v in budget.items() if v is not None}
    if not given and base is None and seed is None:
        return spec
    data = {**spec.model_dump(), "train": {**(base or spec.train).model_dump(), **given}}
    if seed is not None:
        data["seed"] = seed
    try:
        return spec.model_validate(data)
    except ValidationError as exc:
        raise ValueError("; ".join(error_messages(exc))) from None


def _trim_metrics(path: Path, iteration: int) -> None:
    """Drop the metrics of iterations after the checkpoint a run resumes from (logged before a kill -9
    but lost with it): they are about to be trained again, and would appear twice."""
    if not path.exists():
        return
    from hgait_warp.training.checkpoint import atomic_write_bytes

    keep = []
    for line in path.read_text().splitlines(keepends=True):
        try:
            if json.loads(line)["iteration"] > iteration:
                continue
        except (ValueError, KeyError, TypeError):
            continue  # a line cut short by the kill
        keep.append(line if line.endswith("\n") else line + "\n")
    atomic_write_bytes(path, "".join(keep).encode())


def train(
    spec: GaitSpec,
    run_dir: Path,
    device: str = "auto",
    resume: bool = False,
    force: bool = False,
    console: Console | None = None,
    tensorboard: bool = True,
    export: bool = True,
    max_time: float | None = None,
    cuda_graph: bool = True,
    *,
    iterations: int | None = None,
    num_envs: int | None = None,
    checkpoint_every: int | None = None,
    wandb: dict | None = None,
    onnx: bool = True,
    compile_updates: bool = False,
) -> TrainResult:
    """Train ``spec`` into ``run_dir`` until ``spec.train.iterations`` (or ``max_time`` seconds of
    training, whichever comes first); a checkpoint and the exported controller end every run.

    ``device``: ``auto`` (the first GPU, else the CPU), ``cpu``, ``cuda`` or ``cuda:N``, checked before
    anything is written. ``iterations``, ``num_envs``, ``checkpoint_every``: the budget, in place of the
    spec's ``train`` fields (checked as the spec checks them). ``cuda_graph``: replay the rollout and the
    updates as CUDA graphs on a GPU (see ``Runner``). ``wandb``: ``wandb.init`` arguments to log to
    Weights & Biases too (``TrainLogger``). ``onnx``: write ``controller.onnx`` beside the exported
    ``controller.pt`` (``export`` on). ``compile_updates``: ``torch.compile`` each learner's loss (``Runner``; recorded in
    ``provenance.json``). One process writes a run folder at a time
    (``RunDirLocked`` for a second); a new run stopped before its first checkpoint leaves no folder.

    Example::

        from gaitspec import load_spec
        from hgait_warp.training.train import train

        result = train(load_spec("specs/trot.yaml"), "runs/trot", iterations=200, num_envs=1024)
        print(result.controller)  # runs/trot/controller.pt
    """
    from hgait_warp.sim.device import resolve_device

    try:
        device = resolve_device(device)
    except (ValueError, RuntimeError) as exc:
        raise ValueError(f"device {device!r}: {exc}") from None
    if max_time is not None and not (math.isfinite(max_time) and max_time > 0):
        raise ValueError(f"max_time {max_time}: must be a positive number of seconds")
    spec = with_budget(spec, iterations=iterations, num_envs=num_envs, checkpoint_every=checkpoint_every)
    console = console or Console()
    main = hd.is_main()
    held: list[RunLock] = []

    def open_folder() -> tuple[GaitSpec, Path]:
        run_spec, lock = prepare_run_dir(Path(run_dir), spec, resume, force)
        held.append(lock)
        return run_spec, Path(run_dir)

    # Multi-GPU: rank 0 prepares (and locks) the folder; its spec and folder (or its error) go to every rank.
    spec, run_dir = hd.on_main(open_folder)
    progress = _Progress()
    try:
        return _train(
            spec,
            run_dir,
            device,
            resume,
            console,
            tensorboard,
            export,
            max_time,
            cuda_graph,
            progress,
            wandb,
            onnx,
            compile_updates,
        )
    except BaseException:
        if main and not resume and not progress.saved and not progress.trained:
            _remove_unstarted(run_dir)
        raise
    finally:
        for lock in held:
            lock.release()


def _earlier_provenance(run_dir: Path) -> dict:
    """The provenance a resumed run's earlier segment left (empty if none or unreadable)."""
    try:
        earlier = json.loads((run_dir / "provenance.json").read_text())
    except (OSError, ValueError):
        return {}
    return earlier if isinstance(earlier, dict) else {}


def _train(
    spec: GaitSpec,
    run_dir: Path,
    device: str,
    resume: bool,
    console: Console,
    tensorboard: bool,
    export: bool,
    max_time: float | None,
    cuda_graph: bool,
    progress: _Progress,
    wandb: dict | None = None,
    onnx: bool = True,
    compile_updates: bool = False,
) -> TrainResult:
    entered = time.perf_counter()
    commit = git_commit()  # the code the run starts with, whatever is committed while it trains
    imports_s = process_age()  # launch -> here: the interpreter and the imports (torch, Warp, the CLI)
    # Heavy imports here: Warp compiles kernels on first use.
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.export import export_controller, export_onnx_beside
    from hgait_warp.training.logger import TrainLogger
    from hgait_warp.training.runner import Runner

    main = hd.is_main()
    torch.manual_seed(spec.seed)  # the same initial policies on every rank
    env = GaitEnv(spec, spec.train.num_envs, device, spec.seed + hd.rank(), preload=Runner.WARP_MODULES)
    runner = Runner(spec, env, cuda_graph=cuda_graph, compile_updates=compile_updates)
    latest = run_dir / "checkpoints" / "latest.pt"
    if resume:
        runner.load(latest)
        if main:
            _trim_metrics(run_dir / "metrics.jsonl", runner.iteration)
            console.print(f"resumed {run_dir} at iteration {runner.iteration}")

    def checkpoint(*paths: Path) -> Path:
        payload = runner.state_dict()  # collective under torch.distributed
        if main:
            for path in (latest, *paths):
                save_checkpoint(path, payload)
        progress.saved = True
        hd.barrier()  # nobody leaves (and, under torchrun, gets rank 0 killed) before the file is there
        return latest

    stop: list[int] = []
    finishing: list[bool] = [False]

    def on_signal(signum: int, _frame) -> None:
        stop.append(signum)
        if finishing[0] and main:  # the checkpoint and the export complete first: seconds, not minutes
            console.print(
                f"[yellow]{signal.Signals(signum).name}: saving the checkpoint and the controller "
                "first (a few seconds)[/]"
            )

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    logger = None
    setup_s = time.perf_counter() - entered  # the env and learners built (MuJoCo model, Warp modules loaded)
    first_iteration_s: float | None = None  # from here to the first iteration done (kernel compiles, capture)
    start = time.perf_counter()
    interrupted: Interrupted | None = None
    try:
        logger = (
            TrainLogger(run_dir, spec.train.iterations, console=console, tensorboard=tensorboard, wandb=wandb)
            if main
            else None
        )
        while runner.iteration < spec.train.iterations:
            stats = runner.step()
            progress.trained = True
            if first_iteration_s is None:
                first_iteration_s = time.perf_counter() - start
            if logger is not None:
                logger(stats)
            for level, values in (("low", stats.low), ("high", stats.high)):
                if values.get("nan_restored") and main:
                    console.print(
                        f"[bold yellow]warning:[/] iteration {stats.iteration}: the {level}-level update "
                        "left a non-finite parameter and was undone (last good state restored)"
                    )
            if runner.iteration % spec.train.checkpoint_every == 0:
                checkpoint(run_dir / "checkpoints" / f"model_{runner.iteration:06d}.pt")
            # Multi-GPU: a signal on any rank, or its clock, stops every rank at this iteration.
            timed_out = max_time is not None and time.perf_counter() - start >= max_time
            signum, timed_out = hd.max_over_ranks([stop[0] if stop else 0, float(timed_out)])
            if signum:  # stop cleanly: checkpoint, and still export what was learned
                finishing[0] = True
                interrupted = Interrupted(int(signum), checkpoint())
                break
            if timed_out:
                if main:
                    console.print(f"time limit of {max_time:.0f} s reached at iteration {runner.iteration}")
                break
        finishing[0] = True  # from here on a signal waits for the checkpoint and the export
        if interrupted is None:
            runner.env.world.check_overflow()  # the runner checks every 10 iterations; the last ones too
            checkpoint()
        wall = time.perf_counter() - start
        if not main:
            if interrupted is not None:
                raise interrupted
            return TrainResult(run_dir, runner.iteration, runner.env_steps, wall, None)
        controller = None
        if export:
            controller = export_controller(runner, run_dir / "controller.pt")
            if onnx:
                export_onnx_beside(controller)
        # A resumed run's wall time is the whole run's: its earlier segments count too (env steps are in its state).
        earlier = _earlier_provenance(run_dir) if resume else {}
        provenance = {
            "spec": spec.name,
            "spec_hash": spec.hash(),
            "commit": commit,
            "device": device_name(device),
            "num_envs": spec.train.num_envs,  # per process (GPU)
            "world_size": hd.world_size(),
            "iterations": runner.iteration,
            "env_steps": runner.env_steps,
            "wall_time_s": round(earlier.get("wall_time_s", 0.0) + wall, 1),
            "segments": earlier.get("segments", 1) + 1 if resume else 1,  # processes that trained it
            # the wait before training runs (issue 21's cold start): imports, building, the first iteration
            "startup_s": {
                "imports": round(imports_s, 1),
                "setup": round(setup_s, 1),
                "first_iteration": None if first_iteration_s is None else round(first_iteration_s, 1),
            },
            "torch": torch.__version__,
            "compiled_updates": compile_updates,  # numerics equal to float rounding, not bit for bit
            "interrupted": interrupted is not None,
        }
        atomic_write_bytes(run_dir / "provenance.json", (json.dumps(provenance, indent=2) + "\n").encode())
    finally:
        if logger is not None:
            logger.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    if interrupted is not None:
        raise interrupted
    if stop and main:  # a signal during the final checkpoint or the export, which completed
        console.print(
            f"[yellow]{signal.Signals(stop[0]).name} came while the finished run was saved; "
            "its checkpoint, controller and provenance are complete[/]"
        )
    return TrainResult(run_dir, runner.iteration, runner.env_steps, wall, controller)
