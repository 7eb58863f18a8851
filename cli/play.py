"""``hgait play RUN_OR_CONTROLLER``: the controller on one robot in plain MuJoCo (C engine, CPU) —
in the viewer with the command on the keyboard, or headless as a sim-to-sim report."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from cli.common import check_number, fail, fmt, parse_commands

PROFILES = ("steps", "sweep")


def play(
    controller: Annotated[
        Path, typer.Argument(metavar="RUN_OR_CONTROLLER", help="run folder, controller.pt or controller.onnx")
    ],
    command: Annotated[
        str, typer.Option(help="command velocities, m/s: stepped through (viewer) or one report row each (headless)")
    ] = "0.3,0.6,0.9,1.2,1.5",
    profile: Annotated[
        str, typer.Option(help="steps: each --command value held --hold s; sweep: 0.3 → 1.5 m/s ramp over --seconds")
    ] = "steps",
    hold: Annotated[float, typer.Option(min=0.1, help="viewer: seconds each --command value is held")] = 4.0,
    headless: Annotated[
        bool, typer.Option("--headless", help="no viewer: run each command for --seconds and report")
    ] = False,
    seconds: Annotated[
        Optional[float],
        typer.Option(
            min=0.1, help="simulated seconds (headless: per command, default 6; viewer: until the window closes)"
        ),
    ] = None,
    warmup: Annotated[
        float, typer.Option(min=0.0, help="headless: seconds left out at the start of each run (as hgait eval)")
    ] = 2.0,
    as_json: Annotated[bool, typer.Option("--json", help="headless: print the report as JSON on stdout")] = False,
    eval_json: Annotated[
        Optional[Path], typer.Option("--eval", help="MuJoCo Warp eval to compare with (default RUN/eval.json)")
    ] = None,
    friction: Annotated[
        Optional[float], typer.Option(min=0.0, help="sliding friction of every geom (spec: robot.friction)")
    ] = None,
    mass_scale: Annotated[float, typer.Option(min=0.01, help="trunk mass and inertia × this")] = 1.0,
    push: Annotated[
        float,
        typer.Option(
            min=0.0,
            help="sideways velocity kick of the trunk, m/s, every --push-interval s (as hgait eval's --push)",
        ),
    ] = 0.0,
    push_interval: Annotated[float, typer.Option(min=0.05, help="seconds between pushes (as hgait eval's)")] = 3.0,
) -> None:
    """Run a trained controller on one Laikago in MuJoCo's C engine, with our joint PD and control
    rate. The viewer: up/down arrows (or +/-) change the command by 0.1 m/s; a fall resets the robot;
    the status line shows speed, command, gait and CPG period. --headless: a sim-to-sim report per
    command (tracking error, power, falls) beside the run's MuJoCo Warp eval.json."""
    for option, value, lo in (
        ("--hold", hold, 0.1),
        ("--seconds", seconds, 0.1),
        ("--warmup", warmup, 0.0),
        ("--friction", friction, 0.0),
        ("--mass-scale", mass_scale, 0.01),
        ("--push", push, 0.0),
        ("--push-interval", push_interval, 0.05),
    ):
        check_number(option, value, lo)  # typer's min lets inf and nan through
    if profile not in PROFILES:
        fail(f"--profile {profile!r}: use one of {', '.join(PROFILES)}")
    if as_json and not headless:
        fail("--json needs --headless")
    velocities = parse_commands("--command", command)
    from hgait_warp.analysis import play as pl
    from hgait_warp.analysis.evaluate import ControllerNotFound

    try:
        policy, spec, path = pl.load(controller)
    except ControllerNotFound as exc:
        fail(str(exc))
    lo, hi = spec.command.velocity
    player = pl.Player(policy, spec, friction=friction, mass_scale=mass_scale, pushes=pl.Pushes(push, push_interval))
    perturbation = {
        "friction": friction,
        "mass_scale": mass_scale,
        "push": push,
        "push_interval": push_interval if push else None,
    }
    if headless:
        _headless(pl, player, path, velocities, profile, seconds or 6.0, warmup, as_json, eval_json, perturbation)
        return
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        fail("the viewer needs a display and none is set (DISPLAY): use --headless, or run under xvfb-run")
    profile_fn = pl.sweep_profile(seconds or 12.0) if profile == "sweep" else pl.steps_profile(velocities, hold)
    control = pl.CommandControl(profile_fn, lo, hi)
    try:
        pl.run_viewer(
            player, control, seconds=seconds, on_status=lambda line: print(f"\r{line}   ", end="", file=sys.stderr)
        )
    except RuntimeError as exc:  # no display, no OpenGL
        fail(f"the viewer could not open ({exc}); use --headless, or run under a display (xvfb-run)", 1)
    print(file=sys.stderr)


def _headless(pl, player, path: Path, velocities, profile, seconds, warmup, as_json, eval_json, perturbation) -> None:
    if warmup >= seconds:
        fail(f"--warmup {warmup:g} must be shorter than --seconds {seconds:g}")
    eval_path = eval_json or path.parent / "eval.json"
    if eval_json is not None and not eval_path.exists():
        fail(f"--eval {eval_path}: no such file")
    try:
        warp_eval = json.loads(eval_path.read_text()) if eval_path.exists() else None
    except json.JSONDecodeError as exc:
        fail(f"{eval_path}: not JSON ({exc.msg}, line {exc.lineno})")
    import mujoco

    if profile == "sweep":
        result = pl.sim_to_sim(player, [], seconds, warmup, sweep_seconds=seconds)
    else:
        result = pl.sim_to_sim(player, velocities, seconds, warmup)
    report = {
        "controller": str(path),
        "spec": player.spec.name,
        "engine": f"mujoco {mujoco.__version__} (C, CPU), one robot per command",
        "seconds": seconds,
        "warmup": warmup,
        "perturbation": perturbation,
        "eval": str(eval_path) if warp_eval is not None else None,
        "eval_settings": (warp_eval or {}).get("evaluation"),
        "per_command": pl.compare(result, warp_eval),
    }
    if "sweep" in result:
        report["sweep"] = {
            "mujoco": result["sweep"],
            "warp": {"tracking_error": ((warp_eval or {}).get("sweep") or {}).get("tracking_error")},
        }
    if as_json:
        print(json.dumps(report, indent=1))
        return
    _print_table(report)


def _print_table(report: dict) -> None:
    console = Console(width=max(Console().width, 120))
    table = Table(title=f"hgait play · {report['spec']} · MuJoCo (C) vs MuJoCo Warp eval")
    for col in ("v*", "|v−v*| C", "|v−v*| Warp", "Δ", "v C", "P W C", "P W Warp", "T s C", "falls C", "gait C"):
        table.add_column(col, justify="right")
    for row in report["per_command"]:
        m, w, d = row["mujoco"], row["warp"] or {}, row["difference"] or {}
        table.add_row(
            f"{row['command']:.2f}",
            fmt(m["tracking_error"], ".4f"),
            fmt(w.get("tracking_error"), ".4f"),
            fmt(d.get("tracking_error"), "+.4f"),
            fmt(m["speed"], ".3f"),
            fmt(m["power"], ".0f"),
            fmt(w.get("power"), ".0f"),
            fmt(m["period"], ".3f"),
            fmt(m["fall_rate"], ".0%"),
            str(m["gait"] or "—"),
        )
    if report["per_command"]:
        console.print(table)
    if "sweep" in report:
        s = report["sweep"]
        console.print(
            f"sweep 0.3 → 1.5 m/s: |v − v*| C {fmt(s['mujoco']['tracking_error'], '.4f')} · "
            f"Warp {fmt(s['warp']['tracking_error'], '.4f')} · falls {s['mujoco']['falls']}"
        )
    if report["eval"] is None:
        console.print("no eval.json beside the controller: MuJoCo (C) numbers only")
