"""``--set FIELD=VALUE`` overrides (gaitspec.overrides): values read as YAML, the spec re-validated whole,
every problem naming the override and the field."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app
from gaitspec import load_spec
from gaitspec.io import load_spec as load_run_spec
from gaitspec.overrides import OverrideError, apply_overrides

SPECS = Path(__file__).resolve().parents[1] / "specs"


@pytest.fixture(scope="module")
def multigait():
    return load_spec(SPECS / "multigait.yaml")


def test_overrides_set_nested_fields_lists_and_indices(multigait):
    spec = apply_overrides(
        multigait,
        [
            "ppo.epochs=8",
            "policy.high.init_std=0.3",
            "policy.high.learn_std=true",
            "policy.low.hidden=[256, 128]",
            "bands.0.velocity=[0.1, 0.6]",
            "bands.1.velocity=[0.6, 1.0]",
            "transition={mode: smooth, duration: 0.4}",
        ],
    )
    assert spec.ppo.epochs == 8
    assert (spec.policy.high.init_std, spec.policy.high.learn_std) == (0.3, True)
    assert spec.policy.low.hidden == [256, 128]
    assert spec.bands[0].velocity == (0.1, 0.6) and spec.bands[1].velocity == (0.6, 1.0)
    assert spec.transition.mode == "smooth"
    # everything else untouched, and the original spec is not modified
    assert spec.gaits == multigait.gaits and spec.costs == multigait.costs
    assert multigait.ppo.epochs == 4
    assert apply_overrides(multigait, []) is multigait


def test_later_overrides_win(multigait):
    assert apply_overrides(multigait, ["ppo.epochs=8", "ppo.epochs=2"]).ppo.epochs == 2


@pytest.mark.parametrize(
    "override, needle",
    [
        # the words of hgait validate (gaitspec.io), not pydantic's
        ("ppo.epoch=8", "ppo.epoch: unknown key 'epoch'; did you mean 'epochs'?"),
        ("ppo.lr=0.01", "ppo.lr: unknown key 'lr'; did you mean 'learning_rate'?"),
        ("ppo.epochs=0", "ppo.epochs: must be >= 1, got number 0"),
        ("ppo=3", "ppo: expected a mapping, got number 3"),
        ("ppo.epochs", "expected FIELD=VALUE"),
        ("=3", "expected FIELD=VALUE"),
        ("ppo..epochs=3", "expected FIELD=VALUE"),
        ("bands.7.velocity=[1, 2]", "bands.7 is not a section"),
        ("bands.9=[1, 2]", "index 9 is not one"),
        ("ppo.epochs.x=1", "ppo.epochs is not a section"),
        ("ppo.epochs=[", "not valid YAML"),
        ("bands.0.velocity=[0.1, 0.7]", "overlaps"),
    ],
)
def test_bad_overrides_name_the_override_and_the_field(multigait, override, needle):
    with pytest.raises(OverrideError) as info:
        apply_overrides(multigait, [override])
    assert needle in str(info.value)
    assert f"--set {override}" in str(info.value)


def test_train_records_the_overridden_spec_beside_the_run(tmp_path):
    run = tmp_path / "run"
    result = CliRunner().invoke(
        app,
        [
            "train",
            str(SPECS / "trot.yaml"),
            "--device",
            "cpu",
            "--num-envs",
            "2",
            "--iterations",
            "1",
            "--no-tensorboard",
            "--out",
            str(run),
            "--set",
            "ppo.epochs=1",
            "--set",
            "train.rollout_steps=10",
        ],
    )
    assert result.exit_code == 0, result.output
    saved = load_run_spec(run / "spec.yaml")
    assert (saved.ppo.epochs, saved.train.rollout_steps) == (1, 10)
