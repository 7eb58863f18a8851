"""``hgait experiment 1|2``: reproduce one of the paper's experiments, from training to the report.

Experiment 1 trains trot, pace and bound separately and compares them by velocity; experiment 2
trains the multigait controller (the paper's phase jump and our smooth transition) and the
end-to-end baseline. Each controller is trained, evaluated, and the report is written at the end.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from cli.common import FAILURE, err, fail, load_spec_or_exit, resolve_device_or_exit

SPECS = Path(__file__).resolve().parents[1] / "specs"
EXPERIMENTS = {1: ("trot", "pace", "bound"), 2: ("multigait", "multigait-smooth", "baseline")}


def experiment(
    number: Annotated[int, typer.Argument(help="1: trot/pace/bound; 2: multigait vs baseline")],
    device: Annotated[str, typer.Option(help="auto, cpu, cuda or cuda:N")] = "auto",
    out: Annotated[Path, typer.Option(help="folder for the runs and the report")] = Path("experiments"),
    num_envs: Annotated[Optional[int], typer.Option(min=1, help="envs per run (default: the spec's)")] = None,
    iterations: Annotated[Optional[int], typer.Option(min=1, help="iterations per run (default: the spec's)")] = None,
    max_time: Annotated[Optional[float], typer.Option(min=1, help="seconds of training per controller")] = None,
    force: Annotated[bool, typer.Option(help="overwrite existing runs")] = False,
) -> None:
    """Train, evaluate and report one of the paper's two experiments."""
    if number not in EXPERIMENTS:
        fail(f"experiment {number}: the paper has experiments 1 and 2")
    dev = resolve_device_or_exit(device)
    if dev == "cpu":
        err.print("[yellow]notice:[/] training on the CPU; expect a demonstration, not the paper's numbers")
    from hgait_warp.checkpoint import CheckpointError
    from hgait_warp.evaluate import evaluate
    from hgait_warp.report import make_report
    from hgait_warp.train import RunDirExists, train

    evals = []
    for name in EXPERIMENTS[number]:
        spec = load_spec_or_exit(SPECS / f"{name}.yaml")
        budget = {k: v for k, v in (("num_envs", num_envs), ("iterations", iterations)) if v is not None}
        spec = spec.model_copy(update={"train": spec.train.model_copy(update=budget)})
        run_dir = out / name
        err.print(f"[bold]training {name}[/] → {run_dir}")
        try:
            result = train(spec, run_dir, device=dev, force=force, max_time=max_time)
        except (RunDirExists, CheckpointError) as exc:
            fail(str(exc))
        except RuntimeError as exc:
            fail(f"training {name} failed: {exc}", FAILURE)
        err.print(f"evaluating {name}")
        ev = evaluate(result.controller, dev, envs_per_command=256 if dev.startswith("cuda") else 8)
        (run_dir / "eval.json").write_text(json.dumps(ev, indent=1) + "\n")
        evals.append(ev)
    written = make_report(evals, out / "report")
    err.print("report: " + ", ".join(str(p) for p in written))
