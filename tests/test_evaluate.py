"""``hgait eval`` on an exported controller: the commands are held where asked, every env is
recorded, the result follows the report's contract and the report draws it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from gaitspec.io import load_spec
from hgait_warp.analysis.report import make_report, validate_eval

SPECS = Path(__file__).resolve().parents[1] / "specs"


def _controller(name: str, folder: Path) -> Path:
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.export import export_controller
    from hgait_warp.training.runner import Runner

    spec = load_spec(SPECS / f"{name}.yaml")
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": 2, "rollout_steps": 10})})
    return export_controller(Runner(spec, GaitEnv(spec, 2, "cpu")), folder / "controller.pt")


@pytest.fixture(scope="module")
def multigait(tmp_path_factory) -> Path:
    return _controller("multigait", tmp_path_factory.mktemp("eval-mg"))


def test_rollout_holds_each_envs_command(multigait):
    from hgait_warp.analysis.evaluate import load, rollout

    controller, spec = load(multigait, "cpu")
    commands = np.array([0.3, 0.3, 1.2, 1.2], dtype=np.float32)
    r = rollout(controller, spec, commands, seconds=0.5, device="cpu")
    steps = round(0.5 / spec.timing.control_dt)
    assert r.command.shape == r.velocity.shape == r.power.shape == (steps, 4)
    assert r.contact.shape == (steps, 4, 4)
    np.testing.assert_array_equal(r.command, np.broadcast_to(commands, (steps, 4)))
    # the gait follows the bands: trot at 0.3 m/s, bound at 1.2 m/s
    assert (r.gait[:, :2] == spec.gait_names.index("trot")).all()
    assert (r.gait[:, 2:] == spec.gait_names.index("bound")).all()
    assert np.all(r.power[r.alive] >= 0)
    lo, hi = spec.cpg.period
    assert np.all((r.period >= lo - 1e-6) & (r.period <= hi + 1e-6))  # the clamped CPG period


def test_evaluate_reports_every_control_step_of_each_rollout(multigait):
    from hgait_warp.analysis.evaluate import evaluate

    heard: list[tuple[str, int, int]] = []
    evaluate(multigait, "cpu", [0.6], 1, 0.5, 0.1, 0.3, on_progress=lambda *a: heard.append(a))
    for part, seconds in (("commands", 0.5), ("sweep", 0.3)):
        steps = round(seconds / 0.01)  # the 100 Hz control rate, whole CPG periods (5 steps)
        assert [d for p, d, n in heard if p == part] == list(range(1, steps + 1))
        assert {n for p, _, n in heard if p == part} == {steps}
    assert [p for p, *_ in heard] == ["commands"] * 50 + ["sweep"] * 30  # in order, nothing else


def test_a_fixed_period_bypasses_the_high_level(multigait, tmp_path):
    from hgait_warp.analysis.evaluate import load, rollout

    controller, spec = load(multigait, "cpu")
    r = rollout(controller, spec, np.array([0.3, 1.2], dtype=np.float32), seconds=0.2, device="cpu", period=0.3)
    np.testing.assert_allclose(r.period, 0.3, rtol=1e-5)
    # through the CLI: the diagnostic gets a file of its own, never the run's eval.json
    own = multigait.parent / "eval.json"
    before = own.read_bytes() if own.exists() else None
    result = CliRunner().invoke(
        app,
        [
            "eval",
            str(multigait.parent),
            "--device",
            "cpu",
            "--commands",
            "0.6",
            "--envs",
            "1",
            "--seconds",
            "1.0",
            "--warmup",
            "0.2",
            "--sweep",
            "0",
            "--period",
            "0.4",
        ],
    )
    assert result.exit_code == 0, result.output
    ev = json.loads((multigait.parent / "eval-period-0.4.json").read_text())
    assert ev["evaluation"]["fixed_period"] == 0.4
    assert ev["per_command"][0]["period"] == pytest.approx(0.4, rel=1e-4)
    assert (own.read_bytes() if own.exists() else None) == before


def test_a_fixed_period_needs_a_hierarchical_controller(tmp_path):
    controller = _controller("baseline", tmp_path)
    result = CliRunner().invoke(app, ["eval", str(controller), "--device", "cpu", "--period", "0.4"])
    assert result.exit_code == 2 and "hierarchical" in result.output


def test_eval_cli_writes_a_result_the_report_draws(multigait, tmp_path):
    out = tmp_path / "eval.json"
    result = CliRunner().invoke(
        app,
        [
            "eval",
            str(multigait.parent),
            "--device",
            "cpu",
            "--commands",
            "0.3,0.9",
            "--envs",
            "2",
            "--seconds",
            "1.0",
            "--warmup",
            "0.2",
            "--sweep",
            "1.0",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    ev = json.loads(out.read_text())
    validate_eval(ev)
    assert [row["command"] for row in ev["per_command"]] == pytest.approx([0.3, 0.9])
    assert [row["num_envs"] for row in ev["per_command"]] == [2, 2]
    assert {row["gait"] for row in ev["per_command"]} == {"trot", "pace"}
    # the warm-up perturbation makes envs of one command differ: the spread is measured, not 0
    assert all(row["tracking_error_std"] > 0 for row in ev["per_command"])
    assert ev["controller_kind"] == "hierarchical" and ev["transition"] == "jump"
    assert len(ev["sweep"]["time"]) == round(1.0 / 0.01)
    assert ev["evaluation"] == {
        "device": ev["evaluation"]["device"],
        "commit": ev["evaluation"]["commit"],
        "envs_per_command": 2,
        "seconds": 1.0,
        "warmup": 0.2,
        "sweep_seconds": 1.0,
        "fixed_period": None,
        "cpg_period_range": list(load_spec(SPECS / "multigait.yaml").cpg.period),  # what the note below reads
        "randomization": None,
        "trained_with_randomization": False,
    }
    assert ev["evaluation"]["device"].startswith("cpu")
    written = make_report([ev], tmp_path / "report")
    assert any(p.name == "summary.md" for p in written)


def test_eval_of_an_end_to_end_controller(tmp_path):
    path = _controller("baseline", tmp_path)
    result = CliRunner().invoke(
        app,
        [
            "eval",
            str(path),
            "--device",
            "cpu",
            "--commands",
            "0.6",
            "--envs",
            "2",
            "--seconds",
            "0.6",
            "--warmup",
            "0.1",
            "--sweep",
            "0",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    ev = json.loads(result.stdout[result.stdout.index("{") :])
    (row,) = ev["per_command"]
    assert ev["controller_kind"] == "end_to_end"
    assert row["period"] is None and row["gait"] is None  # no CPG, no gait code
    assert ev["evaluation"]["cpg_period_range"] is None


def test_eval_notes_a_cpg_period_parked_at_an_end_of_its_range():
    # quiet-s's bound seed 2 by hand: 0.116 s at 0.3 m/s, then 0.100 / 0.100 / 0.100 / 0.104 in a 0.1-1.2 s range
    from cli.eval import _period_limit_note

    periods = {0.3: 0.116, 0.6: 0.1, 0.9: 0.1, 1.2: 0.1, 1.5: 0.104}
    result = {
        "per_command": [{"command": c, "period": t} for c, t in periods.items()],
        "evaluation": {"cpg_period_range": [0.1, 1.2], "fixed_period": None},
    }
    note = _period_limit_note(result)
    assert "0.6, 0.9, 1.2, 1.5 m/s" in note and "0.1-1.2 s" in note
    assert _period_limit_note({**result, "evaluation": {"cpg_period_range": [0.1, 1.2], "fixed_period": 0.1}}) is None
    assert _period_limit_note({**result, "evaluation": {"cpg_period_range": None}}) is None  # end-to-end
    assert _period_limit_note({**result, "evaluation": {}}) is None  # an eval from before the range was recorded
    following = {0.3: 0.68, 0.6: 0.5, 0.9: 0.4, 1.2: 0.3, 1.5: 0.2}
    assert (
        _period_limit_note({**result, "per_command": [{"command": c, "period": t} for c, t in following.items()]})
        is None
    )
