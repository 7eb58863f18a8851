"""``hgait eval RUN_OR_CONTROLLER``: how well a trained controller tracks, what it costs, which gait it walks."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from cli.common import FAILURE, fail, resolve_device_or_exit


def _commands(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        fail(f"--commands {text!r}: expected comma-separated velocities such as 0.3,0.6,0.9")
    if not values or min(values) <= 0:
        fail(f"--commands {text!r}: every command velocity must be a positive number")
    return values


def _fmt(value, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def evaluate(
    controller: Annotated[Path, typer.Argument(metavar="RUN_OR_CONTROLLER", help="run folder or controller.pt")],
    device: Annotated[str, typer.Option(help="auto, cpu, cuda or cuda:N")] = "auto",
    commands: Annotated[str, typer.Option(help="command velocities, m/s")] = "0.3,0.6,0.9,1.2,1.5",
    envs: Annotated[Optional[int], typer.Option(min=1, help="envs per command (GPU 256, CPU 8)")] = None,
    seconds: Annotated[float, typer.Option(min=0.5, help="seconds simulated per env")] = 8.0,
    warmup: Annotated[float, typer.Option(min=0.0, help="seconds left out at the start (its first half perturbs the actions so envs differ)")] = 2.0,
    sweep: Annotated[float, typer.Option(min=0.0, help="seconds of the 0.3 → 1.5 m/s sweep (0: none)")] = 12.0,
    as_json: Annotated[bool, typer.Option("--json", help="print the JSON result instead of a table")] = False,
    out: Annotated[Optional[Path], typer.Option(help="write the JSON result here (default: RUN/eval.json)")] = None,
    period: Annotated[Optional[float], typer.Option(min=0.01, help="hold the CPG period (s) instead of asking the high level: what the low level makes of it")] = None,
) -> None:
    """Run a trained controller at fixed command velocities (many envs in parallel) and report
    tracking error, power, cost of transport, CPG period, falls, footfall pattern and duty factor."""
    if warmup >= seconds:
        fail(f"--warmup {warmup} must be shorter than --seconds {seconds}")
    velocities = _commands(commands)
    dev = resolve_device_or_exit(device)
    from hgait_warp.evaluate import ControllerNotFound, default_envs_per_command, evaluate as run_eval, resolve_controller

    try:
        path = resolve_controller(controller)
        result = run_eval(path, dev, velocities, envs or default_envs_per_command(dev), seconds,
                          warmup, sweep, period)  # fmt: skip
    except ControllerNotFound as exc:
        fail(str(exc))
    except ValueError as exc:  # e.g. --period for an end-to-end controller
        fail(str(exc))
    except RuntimeError as exc:
        fail(f"evaluation failed: {exc}", FAILURE)
    # a fixed-period diagnostic never replaces the run's own evaluation
    target = out or (path.parent / ("eval.json" if period is None else f"eval-period-{period:g}.json"))
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(result, indent=1) + "\n")
    if as_json:
        print(json.dumps(result, indent=1))
        return
    table = Table(title=f"hgait eval · {result['controller']} ({result['controller_kind']}, {result['transition']})")
    for col in ("v*", "|v−v*| ± sd", "v", "P W", "COT", "T s", "falls", "gait", "footfall vs FR",
                "fid. err", "duty"):  # fmt: skip
        table.add_column(col, justify="right")
    for row in result["per_command"]:
        phases = row.get("footfall_phase") or []
        duty = row.get("duty_factor") or []
        table.add_row(
            f"{row['command']:.2f}", f"{_fmt(row.get('tracking_error'), '.3f')} ± {_fmt(row.get('tracking_error_std'), '.3f')}",
            _fmt(row.get("speed"), ".2f"), _fmt(row.get("power"), ".0f"), _fmt(row.get("cot"), ".2f"),
            _fmt(row.get("period"), ".2f"), _fmt(row.get("fall_rate"), ".0%"), str(row.get("gait") or "—"),
            "/".join(_fmt(p, ".2f") for p in phases), _fmt(row.get("fidelity_error_max"), ".2f"),
            "/".join(_fmt(d, ".1f") for d in duty),
        )  # fmt: skip
    console = Console(width=max(Console().width, 140))
    console.print(table)
    if "sweep" in result:
        console.print(f"sweep 0.3 → 1.5 m/s: mean |v − v_cmd| = {_fmt(result['sweep'].get('tracking_error'), '.3f')} m/s")
    console.print(f"written to {target}")
