"""``hgait bench [SPEC]``: physics ceiling, env step, gait kernels vs eager torch, training, memory."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from cli.common import (
    FAILURE,
    SpecOverrides,
    apply_overrides_or_exit,
    check_output_file,
    err,
    fail,
    load_heavy_modules,
    load_spec_or_exit,
    resolve_device_or_exit,
)
from gaitspec.catalogue import paper_spec
from gaitspec.fields import MAX_ENVS

DEFAULT_SPEC = paper_spec("multigait")


def write_json(path: Path, result: dict) -> None:
    from hgait_warp.training.checkpoint import atomic_write_bytes

    atomic_write_bytes(path, (json.dumps(result, indent=2) + "\n").encode())


def _env_counts(text: str) -> list[int]:
    try:
        counts = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        fail(f"--num-envs {text!r}: expected comma-separated integers such as 4096,16384")
    if not counts or min(counts) < 1 or max(counts) > MAX_ENVS:
        fail(f"--num-envs {text!r}: every env count must be an integer from 1 to {MAX_ENVS:,}")
    return counts


def bench(
    spec_path: Annotated[
        Optional[Path], typer.Argument(metavar="[SPEC]", help="gait spec (default: multigait)")
    ] = None,
    device: Annotated[str, typer.Option(help="auto, cpu, cuda or cuda:N")] = "auto",
    num_envs: Annotated[
        Optional[str], typer.Option(help="env counts, comma-separated (GPU: 4096,16384,65536; CPU: 8)")
    ] = None,
    repeats: Annotated[int, typer.Option(min=1, help="timed calls per figure")] = 50,
    train_iterations: Annotated[int, typer.Option(min=1, help="timed PPO iterations")] = 3,
    as_json: Annotated[bool, typer.Option("--json", help="print the JSON result instead of a table")] = False,
    out: Annotated[Optional[Path], typer.Option(help="also write the JSON result here")] = None,
    plot: Annotated[Optional[Path], typer.Option(help="write a throughput-vs-envs PNG here")] = None,
    compile_updates: Annotated[
        bool, typer.Option("--compile-updates", help="train with each learner's loss torch.compile'd (hgait train's)")
    ] = False,
    overrides: SpecOverrides = None,
) -> None:
    """Measure speed, cost and scale: one process, one run, ratios within the run."""
    spec = apply_overrides_or_exit(load_spec_or_exit(spec_path or DEFAULT_SPEC), overrides)
    if num_envs is not None:
        _env_counts(num_envs)
    # Before the run (minutes on a GPU), not after it: a result that cannot be written is lost.
    if out is not None:
        check_output_file("--out", out)
    if plot is not None:
        if plot.suffix.lower() != ".png":
            fail(f"--plot {plot}: give a .png file")
        check_output_file("--plot", plot)
    load_heavy_modules()
    dev = resolve_device_or_exit(device)
    counts = _env_counts(num_envs or ("4096,16384,65536" if dev.startswith("cuda") else "8"))
    from hgait_warp.analysis import bench as lib

    console = Console(stderr=as_json, width=max(Console().width, 150))
    table = Table(title=f"hgait bench · {spec.name} · {dev}")
    for col in (
        "envs",
        "physics/s",
        "env steps/s",
        "env/ceiling",
        "kernels ms",
        "eager ms",
        "speedup",
        "kernel share",
        "train steps/s",
        "train/ceiling",
        "bytes/env",
        "max envs",
    ):
        table.add_column(col, justify="right")

    def show(r: lib.BenchRow) -> None:
        table.add_row(
            f"{r.num_envs:,}",
            f"{r.physics_steps_per_s:,.0f}",
            f"{r.env_steps_per_s:,.0f}",
            f"{r.env_vs_physics:.2f}",
            f"{r.gait_kernels_ms:.3f}",
            f"{r.eager_torch_ms:.3f}",
            f"{r.kernels_speedup:.1f}×",
            f"{r.kernels_share_of_step:.1%}",
            f"{r.train_env_steps_per_s:,.0f}",
            f"{r.train_vs_physics:.2f}",
            f"{r.bytes_per_env:,.0f}",
            f"{r.max_envs_estimate:,}",
        )
        # one line per env count as soon as it is measured: survives a run cut short
        err.print(
            f"measured {r.num_envs:,} envs: physics {r.physics_steps_per_s:,.0f}/s · env {r.env_steps_per_s:,.0f}/s "
            f"({r.env_vs_physics:.2f} of ceiling) · kernels {r.gait_kernels_ms:.3f} ms vs eager "
            f"{r.eager_torch_ms:.3f} ms · train {r.train_env_steps_per_s:,.0f}/s ({r.train_vs_physics:.2f}) · "
            f"iteration: rollout {r.rollout_ms:.0f} ms (env {r.rollout_env_ms:.0f}; op by op "
            f"{r.rollout_eager_ms:.0f}) + update {r.update_ms:.0f} ms (op by op {r.update_eager_ms:.0f})"
        )
        # the physics the rollout pays: the ceiling's step from the training's own states
        err.print(
            f"  physics from the training's states {r.physics_at_training_states_per_s:,.0f}/s "
            f"({r.physics_at_training_states_per_s / r.physics_steps_per_s:.2f} of the standing ceiling) · "
            f"train {r.train_vs_physics_at_training_states:.2f} of it"
        )
        # domain randomisation's price on the env step
        err.print(
            f"  randomisation: env {r.randomized_env_steps_per_s:,.0f}/s vs {r.nominal_env_steps_per_s:,.0f}/s "
            f"off ({r.randomization_cost:+.1%} step time)"
        )

    try:
        result = lib.run_bench(
            spec,
            counts,
            dev,
            repeats=repeats,
            train_iterations=train_iterations,
            on_row=show,
            compile_updates=compile_updates,
        )
    except lib.BenchFailed as exc:
        if out is not None and exc.partial["rows"]:  # the counts measured before the failure are kept
            write_json(out, {**exc.partial, "incomplete": str(exc)})
            err.print(f"the {len(exc.partial['rows'])} env counts measured before it are in {out}")
        fail(f"benchmark failed: {exc}", FAILURE)
    if out is not None:
        write_json(out, result)
    if plot is not None:
        lib.plot(result, plot)
    if as_json:
        print(json.dumps(result, indent=2))
    else:
        console.print(table)
        console.print(f"device: {result['device']} · commit {result['commit']} · spec {result['spec_hash'][:12]}")
