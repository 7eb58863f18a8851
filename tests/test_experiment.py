"""``hgait experiment 1|2``: every controller of the experiment trained, evaluated and in the report,
one after the other and side by side (one process each)."""

from __future__ import annotations

import json

import pytest
import yaml
from typer.testing import CliRunner

from cli.main import app
from tests.test_sweep import TINY  # the one-iteration run both commands' tests start

SHORT = ["--set", "train.rollout_steps=10"]  # 10 steps an iteration: what is checked is the pipeline, not learning


@pytest.mark.parametrize(
    "number, names, mode",
    [
        (1, ("trot", "pace", "bound"), []),
        (2, ("multigait", "multigait-smooth", "baseline"), ["--side-by-side"]),
    ],
)
def test_an_experiment_ends_in_a_report_of_its_controllers(tmp_path, number, names, mode):
    out = tmp_path / "exp"
    result = CliRunner().invoke(app, ["experiment", str(number), *TINY, *SHORT, *mode, "--out", str(out)])
    assert result.exit_code == 0, result.output
    for name in names:
        assert (out / name / "controller.pt").is_file()
        ev = json.loads((out / name / "eval.json").read_text())
        assert ev["spec"] == name and ev["evaluation"]["envs_per_command"] == 1
        assert json.loads((out / name / "provenance.json").read_text())["iterations"] == 1
        assert yaml.safe_load((out / name / "spec.yaml").read_text())["train"]["rollout_steps"] == 10  # --set
    summary = (out / "report" / "summary.md").read_text()
    assert all(f"| {name} |" in summary for name in names)
    if mode:  # each side-by-side run logged to its own file
        assert all((out / f"{name}.log").read_text() for name in names)


def test_a_failing_side_by_side_run_is_named(tmp_path):
    out = tmp_path / "exp"
    (out / "trot").mkdir(parents=True)
    (out / "trot" / "notes.txt").write_text("an existing run folder\n")  # trot's run refuses it (no --force)
    result = CliRunner().invoke(app, ["experiment", "1", *TINY, *SHORT, "--side-by-side", "--out", str(out)])
    assert result.exit_code == 1
    assert "trot" in result.output and "trot.log" in " ".join(result.output.split())


def test_a_set_that_one_spec_refuses_stops_the_experiment_before_training(tmp_path):
    out = tmp_path / "exp"
    result = CliRunner().invoke(app, ["experiment", "2", *TINY, "--set", "cpg.period=[0.5,0.2]", "--out", str(out)])
    assert result.exit_code == 2
    assert "multigait" in result.output and "cpg.period" in result.output
    assert not out.exists() or not any(out.iterdir())
