"""``hgait sweep FILE``: train the runs of a sweep file side by side on one device, evaluate each, and
compare them in one table (how tools/sweeps/ and results/ were made on the GPU machine)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Annotated, Optional

import typer
import yaml
from rich.console import Console
from rich.table import Table

from cli.common import FAILURE, check_number, err, fail, resolve_device_or_exit
from cli.eval import MAX_SECONDS
from cli.side_by_side import (
    SweepFileError,
    expand_seeds,
    hgait_command,
    parse_seeds,
    read_sweep_file,
    run_side_by_side,
)
from hgait_warp.analysis.eval_result import commands_with_period_parked
from hgait_warp.analysis.seeds import Spread, spread


def sweep(
    file: Annotated[Path, typer.Argument(help="sweep file: NAME SPEC [--set F=V] [--seed N] [--num-envs N] per line")],
    device: Annotated[str, typer.Option(help="auto, cpu, cuda or cuda:N")] = "auto",
    out: Annotated[Optional[Path], typer.Option(help="folder for the runs (default: sweeps/<file name>)")] = None,
    num_envs: Annotated[
        Optional[int], typer.Option(min=1, help="envs per run (default: the spec's; a line's own wins)")
    ] = None,
    iterations: Annotated[Optional[int], typer.Option(min=1, help="iterations per run (default: the spec's)")] = None,
    max_time: Annotated[Optional[float], typer.Option(min=1, help="seconds of training per run")] = None,
    cuda_graph: Annotated[
        bool, typer.Option("--cuda-graph/--no-cuda-graph", help="GPU: train with CUDA graphs (see hgait train)")
    ] = True,
    compile_updates: Annotated[
        bool, typer.Option("--compile-updates", help="torch.compile each learner's loss (see hgait train)")
    ] = False,
    eval_envs: Annotated[Optional[int], typer.Option(min=1, help="eval envs per command (GPU 256, CPU 8)")] = None,
    eval_seconds: Annotated[float, typer.Option(min=0.5, help="seconds simulated per eval env")] = 8.0,
    sweep_seconds: Annotated[
        float, typer.Option("--sweep", min=0.0, help="seconds of the eval's 0.3 → 1.5 m/s sweep (0: none)")
    ] = 12.0,
    seeds: Annotated[
        Optional[str], typer.Option(help="train each line once per seed, e.g. 1,2,3 or 1-5 (runs NAME-sN)")
    ] = None,
    force: Annotated[bool, typer.Option(help="overwrite existing runs")] = False,
    resume: Annotated[
        bool, typer.Option(help="continue the runs already in --out (a finished one is only evaluated), train the rest")
    ] = False,
    evaluate: Annotated[
        bool, typer.Option("--eval/--no-eval", help="evaluate the runs (--no-eval: train only, e.g. one time slice)")
    ] = True,
    eval_only: Annotated[
        bool,
        typer.Option(
            "--eval-only", help="train nothing: evaluate the runs in --out that have a controller and no eval.json"
        ),
    ] = False,
) -> None:
    """Train a sweep file's runs side by side, evaluate each, and print their tracking errors (over seeds:
    the median and range of each line's runs)."""
    check_number("--max-time", max_time, lo=1.0)  # before hours of training, not after them
    check_number("--eval-seconds", eval_seconds, 0.5, MAX_SECONDS)
    check_number("--sweep", sweep_seconds, 0.0, MAX_SECONDS)
    try:
        runs = read_sweep_file(file)
        if seeds is not None:
            runs = expand_seeds(runs, parse_seeds(seeds))
    except SweepFileError as exc:
        fail(str(exc))
    dev = resolve_device_or_exit(device)
    out = Path("sweeps") / file.stem if out is None else out
    if force and resume:
        fail("--force and --resume: give one (--force overwrites the runs, --resume continues them)")
    if eval_only and (force or resume or not evaluate):
        fail("--eval-only trains nothing: it takes neither --force, --resume nor --no-eval")
    existing = [str(out / run.name) for run in runs if (out / run.name).exists()]
    if existing and not (force or resume or eval_only):
        fail(f"{', '.join(existing)} already exist; pass --resume to continue them or --force to overwrite")
    common = [f"--device={dev}", "--no-tensorboard"] + ["--no-cuda-graph"] * (not cuda_graph)
    common += ["--compile-updates"] * compile_updates
    budget = [f"--{k}={v}" for k, v in (("iterations", iterations), ("max-time", max_time)) if v is not None]
    fresh = common + budget + ["--force"] * force + [f"--num-envs={num_envs}"] * (num_envs is not None)
    commands = {}
    for run in [] if eval_only else runs:
        run_dir = out / run.name
        if resume and (run_dir / "checkpoints" / "latest.pt").is_file():
            if _finished(run_dir, iterations):
                err.print(f"{run_dir}: finished, not trained again")
                continue
            # a resumed run keeps its own spec.yaml (the line's options) and env count
            commands[run.name] = hgait_command(
                "train", str(run_dir / "spec.yaml"), f"--resume={run_dir}", *common, *budget
            )
        elif resume and (run_dir / "controller.pt").is_file():
            # a trained run without its checkpoints (shipped runs drop them): nothing to continue, too much to overwrite
            err.print(f"{run_dir}: has a controller but no checkpoint to resume from; not trained again")
        else:  # a line's own options come last, and so win over the common ones
            again = ["--force"] if resume and run_dir.exists() else []  # a folder without a checkpoint holds nothing
            commands[run.name] = hgait_command("train", str(run.spec), f"--out={run_dir}", *fresh, *again, *run.options)
    if commands:
        err.print(f"[bold]training {len(commands)} runs side by side[/] → {out}/ (logs: {out}/NAME/train.log)")
    logs = {name: out / f"{name}.train.log" for name in commands}
    failed = run_side_by_side(commands, logs)
    for name in commands:  # the log beside the run it belongs to (after an earlier segment's), once it exists
        if (out / name).is_dir():
            _append_log(logs[name], out / name / "train.log")
    trained = [run.name for run in runs if (out / run.name / "controller.pt").exists()]
    if not evaluate:
        if failed:
            fail(f"{', '.join(sorted(set(failed)))} failed; see their train.log in {out}", FAILURE)
        return

    # what trained now (its earlier eval, if any, is stale) and what has none; a finished run keeps its own
    stale = {name for name in trained if name in commands}
    to_eval = [name for name in trained if name in stale or not (out / name / "eval.json").exists()]
    err.print(f"[bold]evaluating {len(to_eval)} runs side by side[/] (each: {out}/NAME/eval.txt)")
    envs = [f"--envs={eval_envs}"] if eval_envs is not None else []
    timing = [f"--seconds={eval_seconds}", f"--warmup={min(2.0, eval_seconds / 2)}", f"--sweep={sweep_seconds}"]
    commands = {
        name: hgait_command(
            "eval",
            str(out / name),
            f"--device={dev}",
            *envs,
            *timing,
            f"--out={out / name / 'eval.json'}",
            *["--force"] * (name in stale),
        )
        for name in to_eval
    }
    failed += run_side_by_side(commands, {name: out / name / "eval.txt" for name in to_eval})
    summary = _summary(out, [run for run in runs if (out / run.name / "eval.json").exists()])
    variants = _variants(summary)
    (out / "sweep.json").write_text(
        json.dumps({**summary, **({"variants": variants} if variants else {})}, indent=1) + "\n"
    )
    if summary:
        console = Console(width=max(Console().width, 120))
        console.print(_table(summary))
        if variants:
            console.print(_variant_table(variants))
    if failed:
        fail(f"{', '.join(sorted(set(failed)))} failed; see their train.log / eval.txt in {out}", FAILURE)


def _finished(run_dir: Path, iterations: int | None) -> bool:
    """Whether a run has trained its budget (``iterations``, else its spec.yaml's) and was not interrupted."""
    try:
        provenance = json.loads((run_dir / "provenance.json").read_text())
        target = iterations or yaml.safe_load((run_dir / "spec.yaml").read_text())["train"]["iterations"]
        return not provenance.get("interrupted") and int(provenance["iterations"]) >= int(target)
    except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError):
        return False  # no (readable) provenance: hgait train --resume decides from the checkpoint


def _append_log(log: Path, into: Path) -> None:
    if into.exists():
        with into.open("a") as f:
            f.write("\n--- resumed ---\n" + log.read_text(errors="replace"))
        log.unlink()
    else:
        shutil.move(log, into)


def _summary(out: Path, runs) -> dict[str, dict]:
    summary = {}
    for run in runs:
        ev = json.loads((out / run.name / "eval.json").read_text())
        summary[run.name] = {
            "spec": str(run.spec),
            "options": run.options,
            "variant": run.variant,
            "tracking_error": {f"{c['command']:g}": c["tracking_error"] for c in ev["per_command"]},
            "fall_rate": max(c["fall_rate"] for c in ev["per_command"]),
            # footfall fidelity (cycles; metrics.FIDELITY_TARGET is the bar): the worst leg at each command
            "fidelity_error": {f"{c['command']:g}": c.get("fidelity_error_max") for c in ev["per_command"]},
            "power": {f"{c['command']:g}": c.get("power") for c in ev["per_command"]},  # W, sum |tau qd|
            "period": {f"{c['command']:g}": c.get("period") for c in ev["per_command"]},  # s, the CPG's mean
            "period_at_limit": commands_with_period_parked(ev),  # where the CPG period sits at an end of its range
            "sweep_tracking_error": ev.get("sweep", {}).get("tracking_error"),
        }
    return summary


def _table(summary: dict[str, dict]) -> Table:
    commands = list(next(iter(summary.values()))["tracking_error"])
    table = Table(
        title="hgait sweep · mean |v − v_cmd| (m/s) per command; footfall fidelity error (cycles); "
        "T at clamp: the commands whose CPG period sits at an end of its range"
    )
    columns = ("run", *(f"{c} m/s" for c in commands), "sweep", "falls", "worst fidelity", "T at clamp", "power (W)")
    for column in columns:
        table.add_column(column, justify="left" if column == "run" else "right")
    for name, row in summary.items():
        errors = [f"{row['tracking_error'].get(c, float('nan')):.3f}" for c in commands]
        sweep = row["sweep_tracking_error"]
        fidelity = [f for f in row["fidelity_error"].values() if f is not None]
        power = [f"{p:.0f}" for p in row.get("power", {}).values() if p is not None]
        table.add_row(
            name,
            *errors,
            "–" if sweep is None else f"{sweep:.3f}",
            f"{row['fall_rate']:.0%}",
            f"{max(fidelity):.2f}" if fidelity else "–",
            "–" if row.get("period_at_limit") is None else "/".join(f"{c:g}" for c in row["period_at_limit"]) or "none",
            "/".join(power) or "–",
        )
    return table


def _variants(summary: dict[str, dict]) -> dict[str, dict]:
    """Each variant run over several seeds: per command the median and range of its runs' errors."""
    groups: dict[str, list[dict]] = {}
    for row in summary.values():
        groups.setdefault(row["variant"], []).append(row)
    out = {}
    for variant, rows in groups.items():
        if len(rows) < 2:
            continue
        commands = rows[0]["tracking_error"]
        out[variant] = {
            "runs": len(rows),
            "tracking_error": {
                c: spread([r["tracking_error"][c] for r in rows if c in r["tracking_error"]]) for c in commands
            },
            "sweep_tracking_error": spread(
                [r["sweep_tracking_error"] for r in rows if r["sweep_tracking_error"] is not None]
            ),
            "power": {
                c: spread([r["power"][c] for r in rows if r.get("power", {}).get(c) is not None]) for c in commands
            },
            "fall_rate": max(r["fall_rate"] for r in rows),
        }
    return out


def _variant_table(variants: dict[str, dict]) -> Table:
    commands = list(next(iter(variants.values()))["tracking_error"])
    table = Table(title="over seeds · median \\[min–max] of mean |v − v_cmd| (m/s)")
    for column in ("variant", "seeds", *(f"{c} m/s" for c in commands), "sweep", "falls"):
        table.add_column(column, justify="left" if column == "variant" else "right")
    for name, row in variants.items():
        cells = [Spread(**row["tracking_error"][c]).text() for c in commands]
        sweep = Spread(**row["sweep_tracking_error"]).text()
        table.add_row(name, str(row["runs"]), *cells, sweep, f"{row['fall_rate']:.0%}")
    return table
