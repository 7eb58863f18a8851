"""``hgait train SPEC``: train a spec's controller (both policies, or the end-to-end baseline)."""

from __future__ import annotations

import datetime
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Optional

import typer

from cli.common import (
    FAILURE,
    INTERRUPTED,
    SpecOverrides,
    apply_overrides_or_exit,
    check_number,
    check_output_dir,
    err,
    fail,
    load_heavy_modules,
    load_spec_or_exit,
    resolve_device_or_exit,
)

# On a machine without a GPU a paper-sized run would take days: these keep it to about a minute.
CPU_NUM_ENVS = 16
CPU_ITERATIONS = 3
LOGGERS = ("tensorboard", "wandb")


@dataclass(frozen=True)
class TrainOptions:
    """The command line of one ``hgait train``, as given (checked in ``_train``; ``--gpus`` relaunches it)."""

    spec_path: Path
    device: str = "auto"
    num_envs: int | None = None
    iterations: int | None = None
    seed: int | None = None
    out: Path | None = None
    resume: Path | None = None
    force: bool = False
    checkpoint_every: int | None = None
    no_tensorboard: bool = False
    max_time: float | None = None
    gpus: int = 1
    cuda_graph: bool = True
    overrides: list[str] = field(default_factory=list)
    loggers: list[str] = field(default_factory=lambda: ["tensorboard"])
    onnx: bool = True
    compile_updates: bool = False


def new_run_dir(name: str, root: Path = Path("runs")) -> Path:
    """``runs/<spec>-<date>-<time>``, made now so that it is this run's alone: runs started in the same
    second get ``-2``, ``-3``, ... (mkdir is atomic: two processes never get the same folder)."""
    stem = f"{name}-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    root.mkdir(parents=True, exist_ok=True)
    for n in range(1, 10_000):
        path = root / (stem if n == 1 else f"{stem}-{n}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    fail(f"{root}: no free run folder name for {stem}; give --out")


def train(
    spec_path: Annotated[Path, typer.Argument(metavar="SPEC", help="gait spec (YAML)")],
    device: Annotated[str, typer.Option(help="auto, cpu, cuda or cuda:N")] = "auto",
    num_envs: Annotated[Optional[int], typer.Option(min=1, help="parallel worlds (default: the spec's)")] = None,
    iterations: Annotated[Optional[int], typer.Option(min=1, help="PPO iterations (default: the spec's)")] = None,
    seed: Annotated[Optional[int], typer.Option(min=0, help="seed (default: the spec's)")] = None,
    out: Annotated[Optional[Path], typer.Option(help="run folder (default: runs/<spec>-<time>)")] = None,
    resume: Annotated[Optional[Path], typer.Option(help="continue the run in this folder")] = None,
    force: Annotated[bool, typer.Option(help="overwrite an existing run folder")] = False,
    checkpoint_every: Annotated[Optional[int], typer.Option(min=1, help="iterations between checkpoints")] = None,
    no_tensorboard: Annotated[bool, typer.Option("--no-tensorboard", help="skip TensorBoard events")] = False,
    loggers: Annotated[
        Optional[list[str]],
        typer.Option(
            "--logger",
            help="tensorboard (default) or wandb (Weights & Biases: pip install 'hgait[wandb]'; WANDB_PROJECT, WANDB_MODE=offline apply); repeatable",
        ),
    ] = None,
    max_time: Annotated[Optional[float], typer.Option(min=1, help="stop after this many seconds of training")] = None,
    gpus: Annotated[
        int, typer.Option(min=1, help="processes, one per GPU (torch.distributed; --num-envs worlds each)")
    ] = 1,
    cuda_graph: Annotated[
        bool,
        typer.Option(
            "--cuda-graph/--no-cuda-graph",
            help="GPU: replay the rollout and each learner's update as captured CUDA graphs (--no-cuda-graph: op by op)",
        ),
    ] = True,
    onnx: Annotated[
        bool,
        typer.Option(
            "--onnx/--no-onnx",
            envvar="HGAIT_ONNX",
            help="also write controller.onnx beside controller.pt (about 10 s on a CPU; hgait export RUN makes it later)",
        ),
    ] = True,
    compile_updates: Annotated[
        bool,
        typer.Option(
            "--compile-updates",
            help="torch.compile each learner's loss: faster updates on a GPU (BENCHMARKS.md), equal to float rounding",
        ),
    ] = False,
    overrides: SpecOverrides = None,
) -> None:
    """Train a spec's controller with hierarchical PPO on batched MuJoCo Warp worlds."""
    given = dict(locals())  # the parameters by name, one TrainOptions field each
    options = TrainOptions(**{**given, "overrides": list(overrides or []), "loggers": list(loggers or ["tensorboard"])})
    try:
        _train(options)
    except KeyboardInterrupt:  # Ctrl-C while starting (imports, spec checks): nothing was written yet
        err.print("[yellow]interrupted while starting; nothing was written[/]")
        raise typer.Exit(INTERRUPTED) from None


def _train(o: TrainOptions) -> None:
    load_heavy_modules()
    from hgait_warp.training import distributed

    distributed.quiet_unless_main(err)  # under torchrun, ranks > 0 print nothing
    spec = load_spec_or_exit(o.spec_path)
    if o.overrides and o.resume is not None:
        fail("--set cannot be combined with --resume: a resumed run keeps its own spec.yaml")
    if o.resume is not None and o.out is not None and o.out.resolve() != o.resume.resolve():
        fail(f"--out {o.out} with --resume {o.resume}: a resumed run stays in its own folder; give one of them")
    check_number("--max-time", o.max_time, lo=1.0)
    spec = apply_overrides_or_exit(spec, o.overrides)
    unknown = [name for name in o.loggers if name not in LOGGERS]
    if unknown:
        fail(f"--logger {unknown[0]}: use one of {', '.join(LOGGERS)}")
    if "wandb" in o.loggers:
        import importlib.util

        if importlib.util.find_spec("wandb") is None:
            fail("--logger wandb needs the wandb package: pip install 'hgait[wandb]'")
    no_tensorboard = o.no_tensorboard or "tensorboard" not in o.loggers
    dev = resolve_device_or_exit(o.device)
    if distributed.launched() and o.gpus not in (1, distributed.env_world_size()):
        fail(f"--gpus {o.gpus}: torchrun started {distributed.env_world_size()} processes")
    if o.gpus > 1 and not distributed.launched():
        _launch(o, dev, spec.name)
    budget = {}
    # With --max-time alone the clock is the budget: the spec's iterations, not the demo's 3.
    demo_iterations = o.iterations is None and o.max_time is None
    if dev == "cpu" and o.resume is None and (o.num_envs is None or demo_iterations):
        budget = {"num_envs": o.num_envs or CPU_NUM_ENVS}
        if demo_iterations:
            budget["iterations"] = CPU_ITERATIONS
        length = (
            f"{budget['iterations']} iterations"
            if "iterations" in budget
            else f"up to {o.max_time:g} s"
            if o.iterations is None
            else f"{o.iterations} iterations"
        )
        err.print(
            f"[yellow]notice:[/] no GPU in use: training on the CPU with {budget['num_envs']} envs for "
            f"{length} to show that it works. Pass --num-envs and --iterations (or --max-time) to choose; "
            "a real run wants a GPU (--device cuda)."
        )
    for name, value in (
        ("num_envs", o.num_envs),
        ("iterations", o.iterations),
        ("checkpoint_every", o.checkpoint_every),
    ):
        if value is not None:
            budget[name] = value
    # A resumed run keeps its own budget (its spec.yaml) except for the flags given now: the spec
    # file's defaults (4096 envs) would otherwise replace the run's env count and break the resume.
    budget_from_run = o.resume is not None and (o.resume / "spec.yaml").is_file()
    base_train = load_spec_or_exit(o.resume / "spec.yaml").train if budget_from_run else spec.train
    from hgait_warp.training.train import with_budget

    try:
        spec = with_budget(spec, base_train, o.seed, **budget)
    except ValueError as exc:  # one line naming the field, as --set's errors
        if budget_from_run:  # the run's train section, under another spec
            fail(
                f"{o.resume}: the run's training settings do not fit the spec given ({exc}); was it trained with "
                f"another spec? Resume with {o.resume / 'spec.yaml'}"
            )
        fail(f"options do not fit the spec: {exc}")
    from hgait_warp.training.checkpoint import CheckpointError
    from hgait_warp.training.train import Interrupted, RunDirExists
    from hgait_warp.training.train import train as run_training

    # A folder made here for a run that never starts is removed again.
    made = o.resume is None and (o.out is None or not o.out.exists())
    if o.out is not None and o.resume is None:
        check_output_dir("--out", o.out)  # a file, or a folder this process cannot write in: before any work
    run_dir = o.resume or o.out or new_run_dir(spec.name)
    try:
        dev = distributed.setup(dev)  # joins torchrun's process group (a no-op without torchrun)
        result = run_training(
            spec,
            run_dir,
            device=dev,
            resume=o.resume is not None,
            force=o.force,
            tensorboard=not no_tensorboard,
            max_time=o.max_time,
            cuda_graph=o.cuda_graph,
            wandb=_wandb_options(spec) if "wandb" in o.loggers else None,
            onnx=o.onnx,
            compile_updates=o.compile_updates,
        )
    except (RunDirExists, CheckpointError, ValueError) as exc:
        fail(str(exc))
    except Interrupted as exc:
        err.print(f"[yellow]{exc}[/]; continue with: hgait train {o.spec_path} --resume {run_dir}")
        raise typer.Exit(128 + exc.signum) from None
    except KeyboardInterrupt:  # Ctrl-C before the first iteration (while building the env)
        if o.resume is not None:
            err.print(f"[yellow]interrupted before training resumed; {run_dir} is as it was[/]")
        else:
            err.print("[yellow]interrupted before training started; nothing was saved[/]")
        raise typer.Exit(INTERRUPTED) from None
    except (RuntimeError, OSError) as exc:  # a contact buffer overflow (with the size to set), a full disk
        fail(f"training failed: {exc}", FAILURE)
    finally:
        distributed.teardown()
        if made and run_dir.is_dir() and not any(run_dir.iterdir()):
            run_dir.rmdir()  # the folder new_run_dir made, for a run that never started
    err.print(
        f"done: {result.iterations} iterations, {result.env_steps:,} env steps in {result.wall_time:.0f} s; "
        f"run folder {result.run_dir}" + (f", controller {result.controller}" if result.controller else "")
    )


def _wandb_options(spec) -> dict:
    """wandb.init arguments: the project from WANDB_PROJECT (else hgait), the resolved spec as config."""
    import os

    return {
        "project": os.environ.get("WANDB_PROJECT", "hgait"),
        "config": spec.model_dump(mode="json"),
        "tags": [spec.name, spec.controller],
    }


def _launch(o: TrainOptions, dev: str, name: str) -> None:
    """``--gpus N``: this process becomes torchrun over N copies of this command (without --gpus). The run
    folder is fixed here, so that every rank names the same one."""
    from hgait_warp.training import distributed

    if dev.startswith("cuda"):
        import torch

        if torch.cuda.device_count() < o.gpus:
            fail(f"--gpus {o.gpus}: this host has {torch.cuda.device_count()} CUDA device(s)")
    args = ["train", str(o.spec_path), "--device", o.device]
    if o.resume is not None:
        args += ["--resume", str(o.resume)]
    else:
        args += ["--out", str(o.out or new_run_dir(name))]
    for flag, value in (
        ("--num-envs", o.num_envs),
        ("--iterations", o.iterations),
        ("--seed", o.seed),
        ("--checkpoint-every", o.checkpoint_every),
        ("--max-time", o.max_time),
    ):
        if value is not None:
            args += [flag, str(value)]
    args += ["--force"] * o.force + ["--no-tensorboard"] * o.no_tensorboard + ["--no-cuda-graph"] * (not o.cuda_graph)
    args += ["--no-onnx"] * (not o.onnx) + ["--compile-updates"] * o.compile_updates
    for override in o.overrides:
        args += ["--set", override]
    for logger in o.loggers:
        args += ["--logger", logger]
    err.print(f"starting {o.gpus} processes: torchrun --standalone --nproc-per-node {o.gpus} -m cli {' '.join(args)}")
    distributed.launch(o.gpus, args)
