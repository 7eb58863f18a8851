"""``hgait eval`` under conditions a controller was not trained for, the robustness curves, and their report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from gaitspec.io import load_spec
from gaitspec.randomization import Randomization
from hgait_warp.analysis import robustness as robust
from hgait_warp.analysis.report import ReportError, make_report

SPECS = Path(__file__).resolve().parents[1] / "specs"


def test_conditions_hold_each_value_fixed():
    c = robust.conditions(
        {"kp_scale": [0.9, 1.1]}, friction=0.5, mass_scale=1.2, push=0.5, push_interval=2.0, latency=2
    )
    assert c.friction == (0.5, 0.5) and c.trunk_mass_scale == (1.2, 1.2) and c.latency == (2, 2)
    assert c.pushes.interval == 2.0 and c.pushes.velocity == (0.5, 0.5) and c.kp_scale == (0.9, 1.1)
    assert robust.conditions(push=0.0).pushes is None  # a zero push is no push
    with pytest.raises(ValueError, match="friction"):
        robust.conditions(friction=-1)


def test_under_replaces_the_training_randomisation():
    spec = load_spec(SPECS / "multigait-robust.yaml")
    assert spec.randomization.active
    nominal = robust.under(spec, None)
    assert nominal.randomization == Randomization()
    assert nominal.model_dump(exclude={"randomization"}) == spec.model_dump(exclude={"randomization"})
    assert robust.under(spec, robust.conditions(friction=0.5)).randomization.friction == (0.5, 0.5)
    with pytest.raises(ValueError, match=r"randomization\.pushes\.interval .* multiple of timing\.control_dt"):
        robust.under(spec, robust.conditions(push=0.5, push_interval=0.015))


def _row(value, err, falls):
    return {
        "value": value,
        "tracking_error": err,
        "fall_rate": falls,
        "per_command": [{"command": 0.6, "tracking_error": err, "fall_rate": falls}],
    }


def _eval(name, scale):
    return {
        "controller": name,
        "per_command": [{"command": 0.6, "tracking_error": 0.05}],
        "robustness": {
            "push_interval": 3.0,
            "axes": {
                "friction": [_row(0.3, 0.2 * scale, 0.5), _row(0.8, 0.05, 0.0)],
                "latency": [_row(0, 0.05, 0.0), _row(8, None, 1.0)],
            },
        },
    }


def test_report_draws_and_tabulates_the_curves(tmp_path):
    written = make_report(
        [
            _eval("multigait", 1.0),
            _eval("multigait-robust", 0.5),
            {"controller": "trot", "per_command": [{"command": 0.6, "tracking_error": 0.1}]},
        ],
        tmp_path,
    )
    assert tmp_path / "robustness.png" in written and (tmp_path / "robustness.png").stat().st_size > 0
    summary = (tmp_path / "summary.md").read_text()
    table = summary[summary.index("## Robustness") :]
    assert "| floor friction coefficient | multigait | multigait-robust |" in table  # trot has no curves
    assert "| 0.3 | 0.200 / 50% | 0.100 / 50% |" in table
    assert "| 8 | — | — |" in table


def test_report_without_curves_draws_none(tmp_path):
    written = make_report([{"controller": "trot", "per_command": [{"command": 0.6, "tracking_error": 0.1}]}], tmp_path)
    assert not any(p.name == "robustness.png" for p in written)
    assert "## Robustness" not in (tmp_path / "summary.md").read_text()


def test_malformed_curves_are_a_report_error(tmp_path):
    bad = {
        "controller": "x",
        "per_command": [{"command": 0.6, "tracking_error": 0.1}],
        "robustness": {"axes": {"friction": [1]}},
    }
    with pytest.raises(ReportError, match="robustness.axes.friction"):
        make_report([bad], tmp_path)


# --------------------------------------------------------------------------- on a controller (MuJoCo Warp)
@pytest.fixture(scope="module")
def robust_controller(tmp_path_factory) -> Path:
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.export import export_controller
    from hgait_warp.training.runner import Runner

    spec = load_spec(SPECS / "multigait-robust.yaml")
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": 2, "rollout_steps": 10})})
    folder = tmp_path_factory.mktemp("robust")
    return export_controller(Runner(spec, GaitEnv(spec, 2, "cpu")), folder / "controller.pt")


@pytest.mark.slow
def test_eval_under_a_condition_gets_a_file_of_its_own(robust_controller):
    args = [
        "eval",
        str(robust_controller),
        "--device",
        "cpu",
        "--envs",
        "1",
        "--seconds",
        "0.6",
        "--warmup",
        "0.2",
        "--sweep",
        "0",
        "--commands",
        "0.6",
        "--friction",
        "0.5",
        "--mass-scale",
        "1.2",
        "--push",
        "0.5",
        "--push-interval",
        "0.2",
        "--latency",
        "2",
        "--json",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    written = robust_controller.parent / "eval-friction0.5-mass1.2-push0.5-latency2.json"
    data = json.loads(written.read_text())
    assert not (robust_controller.parent / "eval.json").exists()
    r = data["evaluation"]["randomization"]
    assert r["friction"] == [0.5, 0.5] and r["trunk_mass_scale"] == [1.2, 1.2] and r["latency"] == [2, 2]
    assert r["pushes"] == {"interval": 0.2, "velocity": [0.5, 0.5]}
    assert r["observation_noise"]["joint_vel"] == 0  # the training's noise is not the condition's
    assert data["evaluation"]["trained_with_randomization"] is True


@pytest.mark.slow
def test_rollout_runs_the_conditioned_robot(robust_controller):
    from hgait_warp.analysis.evaluate import load, rollout
    from hgait_warp.sim import robot as R

    controller, spec = load(robust_controller, "cpu")
    mjm = R.laikago_model(spec)
    heavy = robust.under(spec, robust.conditions(mass_scale=1.2))
    r = rollout(controller, heavy, np.array([0.6], dtype=np.float32), seconds=0.1, device="cpu")
    trunk = mjm.body_mass[R.trunk_body_id(mjm)]
    assert r.mass == pytest.approx(mjm.body_mass.sum() + 0.2 * trunk, rel=1e-5)  # the cost of transport's mass


@pytest.mark.slow
def test_robustness_curves_in_the_eval_json(robust_controller, monkeypatch, tmp_path):
    from hgait_warp.analysis.evaluate import evaluate

    monkeypatch.setattr(robust, "AXES", {"friction": (0.5, 1.0), "push": (0.0, 0.5)})
    monkeypatch.setattr(robust, "MAX_WORLDS", 4)  # two conditions side by side a rollout, two rollouts
    seen = []
    result = evaluate(
        robust_controller,
        "cpu",
        commands=(0.6, 1.2),
        envs_per_command=1,
        seconds=0.6,
        warmup=0.2,
        sweep_seconds=0,
        robustness=True,
        on_condition=lambda *a: seen.append(a[:2]),
    )
    curves = result["robustness"]
    assert seen == [("friction", 0.5), ("friction", 1.0), ("push", 0.0), ("push", 0.5)]
    assert list(curves["axes"]) == ["friction", "push"]
    for rows in curves["axes"].values():
        for row in rows:
            assert [c["command"] for c in row["per_command"]] == [0.6, 1.2]
            assert 0 <= row["fall_rate"] <= 1 and row["tracking_error"] >= 0
            errs = [c["tracking_error"] for c in row["per_command"]]
            assert row["tracking_error"] == pytest.approx(np.mean(errs))
    assert result["evaluation"]["randomization"] is None  # the rest of the eval: the nominal robot
    paths = make_report([result], tmp_path)
    assert tmp_path / "robustness.png" in paths


@pytest.mark.parametrize("base", ["multigait", "baseline"])
def test_robust_specs_are_their_base_specs_plus_randomisation(base):
    """specs/NAME-robust.yaml trains NAME's recipe under randomisation: nothing else may drift apart."""
    # multigait-robust keeps the multigait recipe it was shipped with (tools/sweeps/robust-b.txt has the new one)
    plain = load_spec(
        SPECS.parent / "results/superseded/multigait-bd36e62/spec.yaml"
        if base == "multigait"
        else SPECS / f"{base}.yaml"
    )
    robust_spec = load_spec(SPECS / f"{base}-robust.yaml")

    def recipe(spec):  # the training budget and checkpointing aside
        budget = {"iterations": 1, "checkpoint_every": 1}
        return {**spec.model_dump(), "train": spec.train.model_copy(update=budget).model_dump()}

    differ = {k for k, v in recipe(plain).items() if recipe(robust_spec)[k] != v}
    assert differ == {"name", "description", "randomization"}
    r = robust_spec.randomization  # the conditions issue 19 asks the robust controllers to survive
    assert r.friction[0] <= 0.4 and r.friction[1] >= 1.2
    assert r.trunk_mass_scale[0] <= 0.8 and r.trunk_mass_scale[1] >= 1.3
    assert r.pushes.interval == 3.0 and r.pushes.velocity[1] >= 0.5
