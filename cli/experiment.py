"""``hgait experiment 1|2``: reproduce one of the paper's experiments, from training to the report.

Experiment 1 trains trot, pace and bound separately and compares them by velocity; experiment 2
trains the multigait controller (the paper's phase jump and our smooth transition) and the
end-to-end baseline. Each controller is trained, evaluated, and the report is written at the end.
``--side-by-side`` trains the three at once, one process each, sharing the device (how
``results/`` was made: three 8 192-env runs fill an H100 better than one).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from cli.common import (
    FAILURE,
    SpecOverrides,
    check_number,
    check_output_dir,
    err,
    fail,
    load_spec_or_exit,
    resolve_device_or_exit,
)
from cli.eval import MAX_SECONDS
from cli.side_by_side import hgait_command, run_side_by_side
from cli.train import CPU_ITERATIONS, CPU_NUM_ENVS
from gaitspec.catalogue import paper_spec
from gaitspec.overrides import OverrideError, apply_overrides

EXPERIMENTS = {1: ("trot", "pace", "bound"), 2: ("multigait", "multigait-smooth", "baseline")}


def experiment(
    number: Annotated[int, typer.Argument(help="1: trot/pace/bound; 2: multigait vs baseline")],
    device: Annotated[str, typer.Option(help="auto, cpu, cuda or cuda:N")] = "auto",
    out: Annotated[Path, typer.Option(help="folder for the runs and the report")] = Path("experiments"),
    num_envs: Annotated[Optional[int], typer.Option(min=1, help="envs per run (default: the spec's)")] = None,
    iterations: Annotated[Optional[int], typer.Option(min=1, help="iterations per run (default: the spec's)")] = None,
    max_time: Annotated[Optional[float], typer.Option(min=1, help="seconds of training per controller")] = None,
    side_by_side: Annotated[
        bool, typer.Option("--side-by-side", help="train the controllers at once, one process each")
    ] = False,
    eval_envs: Annotated[Optional[int], typer.Option(min=1, help="eval envs per command (GPU 256, CPU 8)")] = None,
    eval_seconds: Annotated[float, typer.Option(min=0.5, help="seconds simulated per eval env")] = 8.0,
    sweep: Annotated[float, typer.Option(min=0.0, help="seconds of the eval's 0.3 → 1.5 m/s sweep (0: none)")] = 12.0,
    force: Annotated[bool, typer.Option(help="overwrite existing runs")] = False,
    onnx: Annotated[
        bool, typer.Option("--onnx/--no-onnx", envvar="HGAIT_ONNX", help="also write each controller.onnx")
    ] = True,
    overrides: SpecOverrides = None,
) -> None:
    """Train, evaluate and report one of the paper's two experiments."""
    if number not in EXPERIMENTS:
        fail(f"experiment {number}: the paper has experiments 1 and 2")
    check_number("--max-time", max_time, lo=1.0)
    check_number("--eval-seconds", eval_seconds, 0.5, MAX_SECONDS)
    check_number("--sweep", sweep, 0.0, MAX_SECONDS)
    check_output_dir("--out", out)
    dev = resolve_device_or_exit(device)
    names = EXPERIMENTS[number]
    overrides = overrides or []
    specs = {}
    for name in names:  # every spec takes every --set, or nothing trains
        try:
            specs[name] = apply_overrides(load_spec_or_exit(paper_spec(name)), overrides)
        except OverrideError as exc:
            fail(f"{name}: {exc}")
    budget = {k: v for k, v in (("num_envs", num_envs), ("iterations", iterations)) if v is not None}
    if dev == "cpu":  # as `hgait train` does: small defaults that show every part working
        demo = (
            {"num_envs": CPU_NUM_ENVS}
            if max_time is not None
            else {"num_envs": CPU_NUM_ENVS, "iterations": CPU_ITERATIONS}
        )
        budget = {**demo, **budget}
        length = f"{budget['iterations']} iterations" if "iterations" in budget else f"up to {max_time:g} s"
        err.print(
            f"[yellow]notice:[/] training on the CPU ({budget['num_envs']} envs, {length} unless "
            "--num-envs/--iterations say otherwise): a demonstration, not the paper's numbers"
        )
    if side_by_side:
        controllers = _train_side_by_side(names, dev, out, budget, max_time, force, onnx, overrides)
    else:
        controllers = [_train_one(name, specs[name], dev, out, budget, max_time, force, onnx) for name in names]

    from hgait_warp.analysis.eval_result import dumps_eval
    from hgait_warp.analysis.evaluate import default_envs_per_command, evaluate
    from hgait_warp.analysis.report import make_report

    evals = []
    for name, controller in zip(names, controllers):
        err.print(f"evaluating {name}")
        envs = eval_envs or default_envs_per_command(dev)
        warmup = min(2.0, eval_seconds / 2)  # as hgait eval: 2 s left out
        ev = evaluate(controller, dev, envs_per_command=envs, seconds=eval_seconds, warmup=warmup, sweep_seconds=sweep)
        (out / name / "eval.json").write_text(dumps_eval(ev))
        evals.append(ev)
    written = make_report(evals, out / "report")
    err.print("report: " + ", ".join(str(p) for p in written))


def _train_one(
    name: str, spec, dev: str, out: Path, budget: dict, max_time: float | None, force: bool, onnx: bool
) -> Path:
    from hgait_warp.training.checkpoint import CheckpointError
    from hgait_warp.training.train import RunDirExists, train

    spec = spec.model_copy(update={"train": spec.train.model_copy(update=budget)})
    err.print(f"[bold]training {name}[/] → {out / name}")
    try:
        controller = train(spec, out / name, device=dev, force=force, max_time=max_time, onnx=onnx).controller
    except (RunDirExists, CheckpointError) as exc:
        fail(str(exc))
    except RuntimeError as exc:
        fail(f"training {name} failed: {exc}", FAILURE)
    if controller is None:
        fail(f"training {name} ended without a controller (see {out / name})", FAILURE)
    return controller


def _train_side_by_side(
    names, dev: str, out: Path, budget: dict, max_time: float | None, force: bool, onnx: bool, overrides: list
) -> list[Path]:
    """One ``hgait train`` process per controller, all at once; each one's output goes to OUT/NAME.log."""
    flags = [f"--device={dev}", "--no-tensorboard"] + ["--force"] * force + ["--no-onnx"] * (not onnx)
    flags += [f"--{k.replace('_', '-')}={v}" for k, v in budget.items()]
    flags += [f"--max-time={max_time}"] if max_time is not None else []
    flags += [arg for override in overrides for arg in ("--set", override)]
    for name in names:
        err.print(f"[bold]training {name}[/] → {out / name} (log: {out / f'{name}.log'})")
    commands = {name: hgait_command("train", str(paper_spec(name)), f"--out={out / name}", *flags) for name in names}
    failed = run_side_by_side(commands, {name: out / f"{name}.log" for name in names})
    if failed:
        fail(f"training {', '.join(failed)} failed; see {', '.join(str(out / f'{n}.log') for n in failed)}", FAILURE)
    return [out / name / "controller.pt" for name in names]
