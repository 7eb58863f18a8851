"""``hgait eval RUN_OR_CONTROLLER``: how well a trained controller tracks, what it costs, which gait it walks."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from cli.common import (
    FAILURE,
    check_number,
    check_output_file,
    err,
    fail,
    fmt,
    load_heavy_modules,
    parse_commands,
    resolve_device_or_exit,
)
from gaitspec.fields import MAX_ENVS
from hgait_warp.analysis.robustness import PUSH_INTERVAL

MAX_SECONDS = 600.0  # per rollout: its records are (steps, envs) arrays on the device


def evaluate(
    controller: Annotated[Path, typer.Argument(metavar="RUN_OR_CONTROLLER", help="run folder or controller.pt")],
    device: Annotated[str, typer.Option(help="auto, cpu, cuda or cuda:N")] = "auto",
    commands: Annotated[str, typer.Option(help="command velocities, m/s")] = "0.3,0.6,0.9,1.2,1.5",
    envs: Annotated[Optional[int], typer.Option(min=1, help="envs per command (GPU 256, CPU 8)")] = None,
    seconds: Annotated[float, typer.Option(min=0.5, help="seconds simulated per env")] = 8.0,
    warmup: Annotated[
        float,
        typer.Option(
            min=0.0, help="seconds left out at the start (its first half perturbs the actions so envs differ)"
        ),
    ] = 2.0,
    sweep: Annotated[float, typer.Option(min=0.0, help="seconds of the 0.3 → 1.5 m/s sweep (0: none)")] = 12.0,
    as_json: Annotated[bool, typer.Option("--json", help="print the JSON result instead of a table")] = False,
    out: Annotated[Optional[Path], typer.Option(help="write the JSON result here (default: RUN/eval.json)")] = None,
    period: Annotated[
        Optional[float],
        typer.Option(
            min=0.01, help="hold the CPG period (s) instead of asking the high level: what the low level makes of it"
        ),
    ] = None,
    # conditions it was not trained for (default: the nominal robot, whatever the training randomised)
    friction: Annotated[
        Optional[float], typer.Option(help="floor friction coefficient (nominal: robot.friction)")
    ] = None,
    mass_scale: Annotated[Optional[float], typer.Option(help="trunk mass (and inertia) x this")] = None,
    push: Annotated[
        Optional[float], typer.Option(help="velocity kick of the trunk, m/s, every --push-interval s")
    ] = None,
    push_interval: Annotated[float, typer.Option(help="seconds between pushes")] = 3.0,
    latency: Annotated[Optional[int], typer.Option(help="physics steps the joint targets reach the PD late")] = None,
    randomization: Annotated[
        Optional[str], typer.Option(help="a spec 'randomization:' mapping in YAML, e.g. '{friction: [0.4, 1.0]}'")
    ] = None,
    robustness: Annotated[
        bool,
        typer.Option(
            "--robustness", help="also sweep friction, trunk mass, pushes and latency (eval.json's 'robustness')"
        ),
    ] = False,
    force: Annotated[bool, typer.Option(help="replace an existing result file")] = False,
) -> None:
    """Run a trained controller at fixed command velocities (many envs in parallel) and report
    tracking error, power, cost of transport, CPG period, falls, footfall pattern and duty factor."""
    check_number("--seconds", seconds, 0.5, MAX_SECONDS)
    check_number("--warmup", warmup, 0.0)
    check_number("--sweep", sweep, 0.0, MAX_SECONDS)
    check_number("--period", period, 0.01, 100.0)
    if warmup >= seconds:
        fail(f"--warmup {warmup} must be shorter than --seconds {seconds}")
    if robustness and seconds <= PUSH_INTERVAL:  # the push axis needs a kick inside the run
        fail(
            f"--robustness: --seconds {seconds} leaves no push in the run (kicks every {PUSH_INTERVAL:g} s from the reset)"
        )
    if push and push_interval >= seconds:
        fail(
            f"--push {push}: --push-interval {push_interval} s is not shorter than --seconds {seconds}: no kick would land"
        )
    velocities = parse_commands("--commands", commands)
    if envs is not None and envs * len(velocities) > MAX_ENVS:
        fail(f"--envs {envs}: {envs} × {len(velocities)} commands is more than {MAX_ENVS:,} envs")
    condition, condition_name = _condition(friction, mass_scale, push, push_interval, latency, randomization)
    load_heavy_modules()
    dev = resolve_device_or_exit(device)
    from hgait_warp.analysis.eval_result import dumps_eval
    from hgait_warp.analysis.evaluate import (
        ControllerNotFound,
        default_envs_per_command,
        resolve_controller,
    )
    from hgait_warp.analysis.evaluate import evaluate as run_eval
    from hgait_warp.training.checkpoint import atomic_write_bytes

    try:
        path = resolve_controller(controller)
    except ControllerNotFound as exc:
        fail(str(exc))
    # A fixed-period diagnostic never replaces the run's own evaluation, and nothing replaces an
    # evaluation without --force (RUN/eval.json may be the one a report or a README cites).
    target = out or (path.parent / ("eval.json" if period is None else f"eval-period-{period:g}.json"))
    if out is None and condition_name:  # nor does an eval under other conditions
        target = target.with_name(f"{target.stem}-{condition_name}.json")
    check_output_file("--out" if out is not None else "the result file", target, force=force)
    progress = _StepProgress() if not as_json and err.is_terminal else None
    try:
        with progress or contextlib.nullcontext():
            result = run_eval(
                path,
                dev,
                velocities,
                envs or default_envs_per_command(dev),
                seconds,
                warmup,
                sweep,
                period,
                condition=condition,
                robustness=robustness,
                on_condition=_progress if robustness and not as_json else None,
                on_progress=progress,
            )
    except ControllerNotFound as exc:
        fail(str(exc))
    except ValueError as exc:  # e.g. --period for an end-to-end controller
        fail(str(exc))
    except RuntimeError as exc:
        fail(f"evaluation failed: {exc}", FAILURE)
    text = dumps_eval(result)
    atomic_write_bytes(target, text.encode())
    if as_json:
        print(text, end="")
        return
    table = Table(title=f"hgait eval · {result['controller']} ({result['controller_kind']}, {result['transition']})")
    for col in ("v*", "|v−v*| ± sd", "v", "P W", "COT", "T s", "falls", "gait", "footfall vs FR", "fid. err", "duty"):
        table.add_column(col, justify="right")
    for row in result["per_command"]:
        phases = row.get("footfall_phase") or []
        duty = row.get("duty_factor") or []
        table.add_row(
            f"{row['command']:.2f}",
            f"{fmt(row.get('tracking_error'), '.3f')} ± {fmt(row.get('tracking_error_std'), '.3f')}",
            fmt(row.get("speed"), ".2f"),
            fmt(row.get("power"), ".0f"),
            fmt(row.get("cot"), ".2f"),
            fmt(row.get("period"), ".2f"),
            fmt(row.get("fall_rate"), ".0%"),
            str(row.get("gait") or "—"),
            "/".join(fmt(p, ".2f") for p in phases),
            fmt(row.get("fidelity_error_max"), ".2f"),
            "/".join(fmt(d, ".1f") for d in duty),
        )
    console = Console(width=max(Console().width, 140))
    console.print(table)
    if "sweep" in result:
        from hgait_warp.analysis import velocity_sweep as vs

        split = vs.sweep_at_changes(result["sweep"])
        parts = [f"{fmt(split['from_rest'], '.3f')} in its first {vs.SWEEP_START:g} s from rest"]
        if split["changes"]:
            parts += [
                f"{fmt(split['at_changes'], '.3f')} within {vs.CHANGE_WINDOW:g} s of its {split['changes']} gait changes",
                f"{fmt(split['between_changes'], '.3f')} between them",
            ]
        else:
            parts.append(f"{fmt(split['between_changes'], '.3f')} after it")
        error = fmt(result["sweep"].get("tracking_error"), ".3f")
        console.print(f"sweep 0.3 → 1.5 m/s: mean |v − v_cmd| = {error} m/s ({', '.join(parts)})")
    if note := _period_limit_note(result):
        console.print(note)
    if "robustness" in result:
        _robustness_table(console, result["robustness"])
    console.print(f"written to {target}")


def _period_limit_note(result: dict) -> str | None:
    """A line when the high level parks the CPG period at an end of its range (None when it does not, for
    an end-to-end controller and for a period held by --period)."""
    from hgait_warp.analysis.eval_result import commands_with_period_parked

    at = commands_with_period_parked(result)
    if not at:
        return None
    limits = result["evaluation"]["cpg_period_range"]
    where = ", ".join(f"{c:g}" for c in at)
    return (
        f"the CPG period sits at an end of its range ({limits[0]:g}-{limits[1]:g} s) at {where} m/s: there the high "
        "level no longer chooses it, and the low level sets the speed alone"
    )


# --------------------------------------------------------------------------- robustness
def _condition(friction, mass_scale, push, push_interval, latency, randomization):
    """The eval condition of the options (None: the nominal robot) and a file-name suffix for it."""
    import yaml
    from pydantic import ValidationError

    from gaitspec.models import error_summary
    from hgait_warp.analysis.robustness import conditions

    base = None
    if randomization is not None:
        try:
            base = yaml.safe_load(randomization)
        except yaml.YAMLError as exc:
            fail(f"--randomization {randomization!r}: not valid YAML ({getattr(exc, 'problem', exc)})")
        if not isinstance(base, dict):
            fail(f"--randomization {randomization!r}: expected a mapping such as '{{friction: [0.4, 1.0]}}'")
    given = {"friction": friction, "mass": mass_scale, "push": push, "latency": latency}
    if base is None and all(v is None for v in given.values()):
        return None, ""
    if push_interval <= 0:
        fail(f"--push-interval {push_interval}: must be a positive number of seconds")
    try:
        condition = conditions(
            base, friction=friction, mass_scale=mass_scale, push=push, push_interval=push_interval, latency=latency
        )
    except ValidationError as exc:
        loc = exc.errors()[0]["loc"]
        field = str(loc[0]) if loc else ""
        option, value = {
            "friction": ("--friction", friction),
            "trunk_mass_scale": ("--mass-scale", mass_scale),
            "pushes": ("--push", push),
            "latency": ("--latency", latency),
        }.get(field, ("", None))
        fail(f"{option if value is not None else '--randomization'}: {error_summary(exc, prefix='randomization')}")
    parts = [f"{k}{v:g}" for k, v in given.items() if v is not None] + (["randomized"] if base else [])
    return condition, "-".join(parts)


class _StepProgress:
    """A transient bar on stderr per rollout of the evaluation (the commands, then the sweep): a CPU
    evaluation takes minutes."""

    def __init__(self):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(
            TextColumn("[bold]hgait eval[/] {task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("control steps · ETA"),
            TimeRemainingColumn(),
            console=err,
            transient=True,
        )
        self.tasks: dict[str, int] = {}

    def __enter__(self):
        self.bar.start()
        return self

    def __exit__(self, *exc) -> None:
        self.bar.stop()

    def __call__(self, part: str, done: int, steps: int) -> None:
        if part not in self.tasks:
            self.tasks[part] = self.bar.add_task(part, total=steps)
        self.bar.update(self.tasks[part], completed=done)


def _progress(axis: str, value: float, row: dict) -> None:
    err.print(
        f"robustness {axis} = {value:g}: |v−v*| {fmt(row.get('tracking_error'), '.3f')} m/s, "
        f"falls {fmt(row.get('fall_rate'), '.0%')}"
    )


def _robustness_table(console: Console, robustness: dict) -> None:
    from hgait_warp.analysis.robustness import AXIS_UNITS

    table = Table(title=f"robustness (pushes every {robustness['push_interval']:g} s)")
    for col in ("axis", "value", "|v−v*| m/s", "falls"):
        table.add_column(col, justify="right")
    for axis, rows in robustness["axes"].items():
        for row in rows:
            table.add_row(
                AXIS_UNITS.get(axis, axis),
                f"{row['value']:g}",
                fmt(row.get("tracking_error"), ".3f"),
                fmt(row.get("fall_rate"), ".0%"),
            )
    console.print(table)
