"""The training display: compact on a terminal (progress bar, a table cut to the terminal's size,
the high level in view), one unwrapped line per iteration in a log file."""

from __future__ import annotations

import io
import json

import pytest
from rich.console import Console

from hgait_warp.training.iteration_stats import IterationStats
from hgait_warp.training.logger import TrainLogger


def stats(iteration: int) -> IterationStats:
    return IterationStats(
        iteration=iteration,
        env_steps=iteration * 4096,
        steps_per_s=123456.0,
        reward=0.0123,
        episode_reward=1.5,
        episode_length=3.2,
        tracking_error=0.081,
        cost_scale=0.31,
        diverged=0,
        falls=0.0004,
        terms={
            f"c{m}_{name}": -0.01 * m
            for m, name in enumerate(
                "angular linear torque joint foot_vz clearance slip orientation smooth leg_phase".split(), 1
            )
        },
        gait_share={"trot": 0.4, "pace": 0.3, "bound": 0.3},
        low={k: 0.5 for k in "loss surrogate value entropy kl lr clip_fraction std grad_norm bounds".split()},
        high={k: 0.25 for k in "loss surrogate value entropy kl lr period_mean period_std".split()},
    )


def render(logger: TrainLogger, renderable, width: int) -> list[str]:
    out = Console(file=io.StringIO(), width=width, force_terminal=False, color_system=None)
    out.print(renderable)
    return out.file.getvalue().rstrip("\n").splitlines()


@pytest.mark.parametrize("width, height", [(80, 24), (120, 30), (200, 50)])
def test_terminal_display_fits_the_terminal_and_shows_the_high_level(tmp_path, width, height):
    console = Console(file=io.StringIO(), width=width, height=height, force_terminal=True, color_system=None)
    logger = TrainLogger(tmp_path, 100, console=console, tensorboard=False)
    try:
        for i in (1, 2, 3):
            logger(stats(i))
        lines = render(logger, logger.display(stats(3)), width)
    finally:
        logger.close()
    assert len(lines) <= height - 2, "\n".join(lines)
    assert all(len(line) <= width for line in lines)
    text = "\n".join(lines)
    assert "3/100" in text and "elapsed" in text and "ETA" in text  # the progress bar
    assert "high period_mean" in text and "env steps/s" in text and "gait trot" in text


def test_a_small_terminal_says_what_was_left_out(tmp_path):
    logger = TrainLogger(tmp_path, 10, console=Console(file=io.StringIO(), width=70, height=12), tensorboard=False)
    table = logger.table(stats(1), width=70, height=12)
    lines = render(logger, table, 70)
    assert len(lines) <= 12 - 5 + 2  # rows plus the title and its blank line
    assert "more" in lines[-1] and "metrics.jsonl" in lines[-1]
    logger.close()


def test_log_file_gets_one_unwrapped_line_per_iteration(tmp_path):
    log = io.StringIO()
    console = Console(file=log, width=80, force_terminal=False)  # a pipe: rich would wrap at 80
    logger = TrainLogger(tmp_path, 50, console=console, tensorboard=False)
    for i in (1, 2):
        logger(stats(i))
    logger.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 2 and all(len(line) > 80 for line in lines)
    assert lines[1].startswith("it     2/50") and "ETA" in lines[1] and "high loss" in lines[1]
    records = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in records] == [1, 2] and records[0]["high/period_mean"] == 0.25


def test_eta_from_the_pace_of_this_process(tmp_path, monkeypatch):
    clock = iter([100.0, 110.0])  # logger start, then 10 s later after 5 iterations of a resumed run
    monkeypatch.setattr("hgait_warp.training.logger.time.perf_counter", lambda: next(clock))
    logger = TrainLogger(tmp_path, 30, console=Console(file=io.StringIO()), tensorboard=False)
    logger.first = 10  # resumed at iteration 10
    elapsed, remaining = logger.timing(15)
    assert (elapsed, remaining) == (10.0, pytest.approx(10.0 / 5 * 15))
    logger.close()


def test_wandb_logs_the_same_scalars_offline(tmp_path, monkeypatch):
    wandb = pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    logger = TrainLogger(
        tmp_path,
        5,
        console=Console(file=io.StringIO()),
        tensorboard=False,
        wandb={"project": "hgait-test", "config": {"spec": "t"}},
    )
    run = logger.wandb_run
    for i in (1, 2):
        logger(stats(i))
    summary = dict(run.summary)
    logger.close()
    assert summary["train/reward"] == pytest.approx(0.0123) and summary["high/period_mean"] == 0.25
    assert summary["env_steps"] == 2 * 4096
    assert run.config["spec"] == "t" and run.name == tmp_path.name
    assert list((tmp_path / "wandb").glob("offline-run-*/run-*.wandb"))  # the offline run, to `wandb sync`
    assert wandb.run is None  # finished


def test_cli_unknown_logger_is_a_one_line_error():
    from pathlib import Path

    from typer.testing import CliRunner

    from cli.main import app

    spec = Path(__file__).resolve().parents[1] / "specs" / "trot.yaml"
    result = CliRunner().invoke(app, ["train", str(spec), "--device", "cpu", "--logger", "mlflow"])
    assert result.exit_code == 2 and "--logger mlflow" in result.output
