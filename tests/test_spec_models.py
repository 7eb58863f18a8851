"""The shipped specs, the paper's values, YAML round trips, phase expressions and import hygiene."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import gaitspec
from cli.main import app
from gaitspec import Gait, GaitSpec, PhaseSyntaxError, format_phase, parse_phase
from gaitspec.io import SpecError, dump_spec, load_spec, save_spec, spec_from_yaml

ROOT = Path(__file__).resolve().parents[1]
SPECS = sorted((ROOT / "specs").glob("*.yaml"))
PI = math.pi
PAPER_WEIGHTS = (120.0, 500.0, 0.5, 0.02, 1.0, 1.5e4, 200.0, 100.0, 0.5, 300.0)  # w1..w10


def test_the_paper_specs_are_shipped():
    names = {p.stem for p in SPECS}
    assert {"trot", "pace", "bound", "multigait", "baseline", "walk"} <= names


@pytest.mark.parametrize("path", SPECS, ids=lambda p: p.name)
def test_shipped_spec_loads_and_round_trips(path):
    spec = load_spec(path)
    text = dump_spec(spec)
    again = spec_from_yaml(text)
    assert again == spec
    assert dump_spec(again) == text  # YAML -> model -> YAML is a fixed point
    assert again.hash() == spec.hash()


@pytest.mark.parametrize("path", SPECS, ids=lambda p: p.name)
def test_shipped_spec_has_the_papers_values(path):
    spec = load_spec(path)
    weights = list(PAPER_WEIGHTS[:9] + ((0.0,) if spec.controller == "end_to_end" else PAPER_WEIGHTS[9:]))
    if spec.costs.torque_norm == "power":  # c3 prices mechanical power instead (specs/pace.yaml says why)
        weights[2] = spec.costs.torque.weight
    assert spec.costs.weights() == tuple(weights)
    assert spec.costs.foot_clearance.target_height == 0.07
    assert (spec.curriculum.k_c0, spec.curriculum.k_d) == (0.3, 0.999)
    assert spec.timing.sim_dt == 0.0025
    assert spec.timing.control_dt == 0.01 and 1 / spec.timing.control_dt == pytest.approx(100)  # 100 Hz
    assert spec.timing.cpg_dt == 0.05 and 1 / spec.timing.cpg_dt == pytest.approx(20)  # 20 Hz
    # their CPG may reach 1.2 s (trot.yaml says why); the draws keep the paper's range
    if path.stem in ("trot", "pace", "multigait", "multigait-smooth"):
        assert spec.cpg.period == (0.1, 1.2) and spec.train.random_period.period == (0.1, 1.0)
    elif path.stem == "bound":  # its draws end at 0.6 s (bound.yaml says why)
        assert spec.cpg.period == (0.1, 1.2) and spec.train.random_period.period == (0.1, 0.6)
    else:
        assert spec.cpg.period == (0.1, 1.0)
    # c2's second kernel sharper in bound and both multigaits (their specs say why)
    sharp = path.stem in ("bound", "multigait", "multigait-smooth")
    assert spec.costs.linear_kernel_sharpness == ((1.0, 30.0) if sharp else (1.0, 10.0))
    assert spec.policy.high.hidden == [128] and spec.policy.low.hidden == [128, 128]
    assert spec.policy.high.activation == spec.policy.low.activation == "leaky_relu"
    if path.stem != "walk":  # our own gait, over the speeds a walk covers
        assert spec.command.velocity == (0.1, 1.5)


@pytest.mark.parametrize(
    ("name", "phase"),
    [
        ("trot", (PI, 0, 0, PI)),
        ("pace", (PI, 0, PI, 0)),
        ("bound", (PI, PI, 0, 0)),
        ("walk", (0, PI, 1.5 * PI, 0.5 * PI)),
    ],
)
def test_single_gait_specs(name, phase):
    spec = load_spec(ROOT / "specs" / f"{name}.yaml")
    assert spec.controller == "hierarchical"
    assert spec.gaits[name].phase == phase
    assert [(b.gait, b.velocity) for b in spec.bands] == [(name, spec.command.velocity)]
    assert gaitspec.CATALOGUE[name].phase == phase


@pytest.mark.parametrize("stem", ["multigait", "multigait-smooth"])
def test_multigait_bands(stem):
    spec = load_spec(ROOT / "specs" / f"{stem}.yaml")
    assert spec.gait_names == ["trot", "pace", "bound"]
    assert spec.band_edges == [0.5, 1.0, 1.5]
    assert [b.velocity[0] for b in spec.sorted_bands] == [0.1, 0.5, 1.0]
    assert spec.gaits["trot"].phase == (PI, 0, 0, PI)
    assert spec.gaits["pace"].phase == (PI, 0, PI, 0)
    assert spec.gaits["bound"].phase == (PI, PI, 0, 0)
    assert spec.transition.mode == ("jump" if stem == "multigait" else "smooth")


def test_baseline_is_end_to_end_without_leg_phase_cost():
    spec = load_spec(ROOT / "specs" / "baseline.yaml")
    assert spec.controller == "end_to_end"
    assert spec.costs.leg_phase.weight == 0
    assert spec.gaits == {} and spec.bands == []


def test_hgait_validate_specs_folder_is_clean():
    result = CliRunner().invoke(app, ["validate", str(ROOT / "specs")])
    assert result.exit_code == 0, result.output
    assert "error" not in result.output.split("checked:")[0]
    assert result.output.strip().endswith(f"{len(SPECS)} files checked: 0 errors, 0 warnings")


def test_hgait_schema_prints_the_json_schema():
    result = CliRunner().invoke(app, ["schema"])
    assert result.exit_code == 0
    schema = json.loads(result.output)
    assert schema["title"] == "GaitSpec"
    assert set(GaitSpec.model_fields) == set(schema["properties"])
    phase = schema["$defs"]["Gait"]["properties"]["phase"]["prefixItems"][0]
    number, expression = phase["anyOf"]  # editors must accept phase expressions as well as numbers
    assert number == {"type": "number"} and expression["type"] == "string"
    assert re.fullmatch(expression["pattern"], "1.5pi") and re.fullmatch(expression["pattern"], "3*pi/2")


# --------------------------------------------------------------------------- library use
def test_readme_example():
    # The README's example, verbatim.
    import gaitspec
    from gaitspec.io import dump_spec, spec_from_yaml

    spec = gaitspec.GaitSpec(
        name="walk-trot",
        gaits={"walk": gaitspec.gait("walk"), "trot": gaitspec.gait("trot")},
        bands=[{"gait": "walk", "velocity": [0.1, 0.6]}, {"gait": "trot", "velocity": [0.6, 1.5]}],
        transition={"mode": "smooth", "duration": 0.4},
    )
    text = dump_spec(spec)
    assert spec_from_yaml(text) == spec


def test_readme_python_blocks_run():
    # Keeps the README's example true as the library grows (the test above is a copy of it).
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    # (the rsl_rl example trains: tests/test_rsl_rl_env.py runs it at a small size)
    examples = [b for b in blocks if "gaitspec.io" in b and "rsl_rl" not in b]
    assert examples
    for block in examples:
        exec(compile(block, "README.md", "exec"), {})


def test_custom_gait_in_python(tmp_path):
    gallop = Gait(phase=(0, "0.2pi", "pi", "1.2*pi"), description="rotary gallop")
    spec = GaitSpec(
        name="trot-gallop",
        command={"velocity": (0.2, 2.0)},
        gaits={"trot": gaitspec.gait("trot"), "gallop": gallop},
        bands=[{"gait": "trot", "velocity": (0.2, 1.2)}, {"gait": "gallop", "velocity": (1.2, 2.0)}],
        costs={"leg_phase": {"weight": 150}},
    )
    assert spec.gait_names == ["trot", "gallop"]
    assert spec.gaits["gallop"].phase[1] == pytest.approx(0.2 * PI)
    path = tmp_path / "trot-gallop.yaml"
    save_spec(spec, path)
    assert load_spec(path) == spec
    result = CliRunner().invoke(app, ["validate", "--strict", str(path)])
    assert result.exit_code == 0, result.output


def test_python_spec_is_validated_too():
    with pytest.raises(ValueError, match="undefined gait"):
        GaitSpec(name="x", gaits={"trot": gaitspec.gait("trot")}, bands=[{"gait": "walk", "velocity": (0.1, 1.5)}])


def test_dump_writes_every_default_and_phases_as_expressions():
    spec = spec_from_yaml("name: w\ngaits:\n  walk: {phase: [0, pi, 1.5pi, 0.5pi]}\n")
    text = dump_spec(spec)
    assert "phase: [0.0, pi, 1.5pi, 0.5pi]" in text
    for section in GaitSpec.model_fields:
        assert re.search(rf"^{section}:", text, flags=re.M), section


def test_spec_error_renders_file_line_column_field():
    with pytest.raises(SpecError) as info:
        spec_from_yaml("name: x\ngaits:\n  trot:\n    phase: [pi, 0, 0]\n", source="specs/x.yaml")
    expected = "specs/x.yaml:4:12: gaits.trot.phase: expected 4 values (one per leg FR, FL, RR, RL), got 3"
    assert str(info.value) == expected
    assert [p.severity for p in info.value.problems] == ["error"]


# --------------------------------------------------------------------------- phase expressions
@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("pi", PI),
        ("π", PI),
        ("0.5pi", 0.5 * PI),
        ("3*pi/2", 1.5 * PI),
        ("-pi/4", -PI / 4),
        ("(1+1)*pi", 2 * PI),
        ("1.5 pi", 1.5 * PI),
        ("2", 2.0),
        (".25", 0.25),
        ("1e-3", 1e-3),
        (1, 1.0),
        (0.5, 0.5),
    ],
)
def test_phase_expressions(text, value):
    assert parse_phase(text) == pytest.approx(value, abs=0, rel=1e-15)


@pytest.mark.parametrize(
    "text",
    ["", "   ", "pie", "2pi pi", "pi*", "(pi", "pi)", "1/0", "__import__('os')", "pi; 1", "e", "1 2", "x" * 100]
    + [True, None, [1]],
)
def test_phase_garbage_is_rejected(text):
    with pytest.raises(PhaseSyntaxError):
        parse_phase(text)


def test_phase_is_never_evaluated(monkeypatch):
    import builtins

    def no_eval(*args, **kwargs):
        raise AssertionError("eval must not be called")

    monkeypatch.setattr(builtins, "eval", no_eval)
    monkeypatch.setattr(builtins, "exec", no_eval)
    assert parse_phase("3*pi/2") == pytest.approx(1.5 * PI)
    with pytest.raises(PhaseSyntaxError):
        parse_phase("__import__('os').system('true')")


@pytest.mark.parametrize("value", [PI, -PI, 0.25 * PI, 10000.25 * PI, 1e20 * PI, 0.1, -3.0, 1.7e308, 5e-324])
def test_format_phase_round_trips(value):
    assert parse_phase(format_phase(value)) == value


# --------------------------------------------------------------------------- import hygiene
@pytest.mark.parametrize("module", ["gaitspec", "gaitspec.io", "gaitspec.lint", "cli.main"])
def test_import_pulls_no_warp_mujoco_or_torch(module):
    code = (
        f"import {module}, sys; "
        "heavy = [m for m in ('torch', 'warp', 'mujoco', 'mujoco_warp') if m in sys.modules]; "
        "print(heavy); sys.exit(1 if heavy else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr


# --------------------------------------------------------------------------- the high level's PPO settings
def test_ppo_high_lays_its_fields_over_ppo():
    spec = GaitSpec.model_validate(
        {
            "name": "x",
            "gaits": {"trot": {"phase": ["pi", 0, 0, "pi"]}},
            "ppo": {"gamma": 0.99, "epochs": 5},
            "ppo_high": {"gamma": 0.95},
        }
    )
    high = spec.high_ppo()
    assert (high.gamma, high.epochs) == (0.95, 5)  # its own gamma, the rest from ppo
    assert spec.ppo.gamma == 0.99
    assert GaitSpec.model_validate({**spec.model_dump(), "ppo_high": {}}).high_ppo() == spec.ppo


@pytest.mark.parametrize(
    "ppo_high, controller, needle",
    [
        ({"gama": 0.9}, "hierarchical", "ppo_high.gama: Extra inputs"),
        ({"gamma": 2}, "hierarchical", "ppo_high.gamma: Input should be less than 1"),
        ({"gamma": 0.9}, "end_to_end", "an end_to_end controller has no high level"),
    ],
)
def test_ppo_high_errors_name_the_field(ppo_high, controller, needle):
    data = {"name": "x", "controller": controller, "ppo_high": ppo_high}
    if controller == "hierarchical":
        data["gaits"] = {"trot": {"phase": ["pi", 0, 0, "pi"]}}
    with pytest.raises(ValueError, match=needle):
        GaitSpec.model_validate(data)


def test_shipped_results_record_the_hash_of_their_spec():
    # A spec keeps its hash as fields are added (an empty ppo_high stays out of it): the provenance of
    # every shipped controller names the hash of the spec.yaml beside it.
    results = Path(__file__).resolve().parents[1] / "results"
    runs = [p.parent for p in results.glob("*/provenance.json")]
    assert runs, "no shipped results"
    for run in runs:
        assert load_spec(run / "spec.yaml").hash() == json.loads((run / "provenance.json").read_text())["spec_hash"], (
            run
        )


def test_shipped_results_were_trained_from_the_specs_of_the_same_name():
    # `hgait train specs/NAME.yaml` runs the experiment of results/NAME (the training budget aside).
    root = Path(__file__).resolve().parents[1]
    for run in (p.parent for p in (root / "results").glob("*/spec.yaml")):
        shipped = load_spec(run / "spec.yaml").compat_hash()
        assert load_spec(root / "specs" / f"{run.name}.yaml").compat_hash() == shipped, run.name


# --------------------------------------------------------------------------- the cost curriculum's schedules
def test_the_budget_schedule_reaches_k_c_final_at_the_end_of_the_budget():
    # k_c(n) = k_c0 ** (rate ** n): the budget's rate puts k_c at k_c_final after train.iterations, whatever
    # their number (float64 reference: repeated powering, as the runner does it)
    for iterations in (1, 7, 470, 10_000):
        c = gaitspec.Curriculum(schedule="budget", k_c0=0.3, k_c_final=0.95)
        rate, k_c = c.rate(iterations), 0.3
        for _ in range(iterations):
            k_c = k_c**rate
        assert k_c == pytest.approx(0.95, rel=1e-9), iterations
        assert 0.3 ** (rate ** (iterations // 2)) < 0.95  # and rises to it, never past it before the end
    # the paper's schedule keeps its fixed exponent whatever the budget
    assert gaitspec.Curriculum(k_d=0.999).rate(470) == 0.999
    assert gaitspec.Curriculum(k_d=0.999).advance(0.5, 10, 470) == 0.5**0.999
    assert 0.3 ** (0.999**470) == pytest.approx(0.472, abs=1e-3)  # where the 470-iteration runs ended


def test_the_budget_schedule_is_validated_and_hashed():
    with pytest.raises(ValueError, match="k_c_final .* must exceed k_c0"):
        gaitspec.Curriculum(schedule="budget", k_c0=0.5, k_c_final=0.4)
    spec = load_spec(ROOT / "specs" / "multigait-robust.yaml")  # the paper's schedule
    budget = spec.model_copy(update={"curriculum": gaitspec.Curriculum(schedule="budget")})
    assert budget.hash() != spec.hash() and budget.compat_hash() != spec.compat_hash()
    # the paper's schedule stays out of the hash at its defaults: shipped provenance keeps matching
    assert "schedule" not in json.dumps(spec.model_dump(mode="json", exclude=spec._unset_since_v1())["curriculum"])


def test_the_budget_schedule_ends_at_k_c_final_when_a_resume_changes_the_budget():
    # advance(k_c, done, N) takes k_c to k_c_final in the N - done iterations left: unchanged budget = the
    # closed form k_c0 ** (rate ** n); a budget raised or cut on resume still ends at k_c_final; past it, held
    c = gaitspec.Curriculum(schedule="budget", k_c0=0.3, k_c_final=0.97)
    k_c, rate = 0.3, c.rate(360)
    for n in range(360):
        k_c = c.advance(k_c, n, 360)
        assert k_c == pytest.approx(0.3 ** (rate ** (n + 1)), rel=1e-12)
    for first, budget in ((300, 500), (300, 320), (100, 360)):
        k_c = 0.3
        for n in range(first):
            k_c = c.advance(k_c, n, 360)
        for n in range(first, budget):
            k_c = c.advance(k_c, n, budget)
        assert k_c == pytest.approx(0.97, rel=1e-12), (first, budget)
    assert c.advance(0.97, 360, 360) == 0.97 and c.advance(0.5, 400, 360) == 0.5
