"""Every lint of ``hgait validate`` on a broken spec, with the exact line, column and field it reports."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app
from gaitspec.io import SpecError, load_spec, spec_from_yaml
from gaitspec.lint import lint_file, lint_paths
from gaitspec.yaml_source import MAX_NODES

DATA = Path(__file__).parent / "data" / "lint"
ROOT = Path(__file__).resolve().parents[1]

# fixture -> [(line, column, severity, field, words the message must hold)], every problem of the file
EXPECTED = {
    "syntax.yaml": [(4, 30, "error", "", "YAML syntax error: while parsing a flow sequence on line 4")],
    "unknown_key.yaml": [
        (4, 3, "error", "robot.kpp", "unknown key 'kpp'; did you mean 'kp'?"),
        (6, 33, "error", "gaits.trot.speed", "unknown key 'speed'"),
    ],
    "wrong_type.yaml": [
        (3, 13, "error", "controller", "must be 'hierarchical' or 'end_to_end', got string 'cpg'"),
        (5, 7, "error", "robot.kd", "expected a number, got boolean 'no'"),
        (7, 11, "error", "timing.sim_dt", "expected a number, got string 'fast'"),
        (9, 13, "error", "train.num_envs", "expected an integer, got number 12.5"),
    ],
    "non_finite.yaml": [
        (4, 7, "error", "robot.kp", "must be a finite number, got number inf"),
        (6, 19, "error", "cpg.initial_period", "must be a finite number, got number nan"),
        (8, 28, "error", "gaits.trot.phase.3", "phase -inf is not finite"),
    ],
    "phase_length.yaml": [
        (9, 17, "error", "gaits.pace.phase", "expected 4 values (one per leg FR, FL, RR, RL), got 5"),
        (12, 7, "error", "gaits.trot.phase", "expected 4 values (one per leg FR, FL, RR, RL), got 3"),
    ],
    "bands_overlap.yaml": [(7, 28, "error", "bands.1.velocity", "band overlaps band 0 on (0.6, 0.8]")],
    "bands_gap.yaml": [(9, 15, "error", "bands.1.velocity", "gap between bands 0 and 1: (0.5, 0.7]")],
    "bands_outside.yaml": [
        (8, 29, "error", "bands.0.velocity", "highest band ends at 1.5, command range at 1.2"),
        (9, 28, "error", "bands.1.velocity", "lowest band starts at 0.0, command range at 0.2"),
    ],
    "band_gait.yaml": [(6, 12, "error", "bands.1.gait", "band names undefined gait 'gallop' (defined: trot)")],
    "rates.yaml": [
        (5, 11, "error", "timing.cpg_dt", "cpg_dt (0.035) must be an integer multiple of control_dt (0.01)")
    ],
    "period_empty.yaml": [(3, 11, "error", "cpg.period", "interval is empty: lower 0.5 must be below upper 0.2")],
    "period_nonpositive.yaml": [(3, 11, "error", "cpg.period", "period bounds must be positive, got lower bound 0")],
    "curriculum.yaml": [
        (3, 9, "error", "curriculum.k_c0", "must be > 0, got number 0"),
        (4, 8, "error", "curriculum.k_d", "must be < 1, got number 1.0"),
    ],
    "negative_weight.yaml": [
        (3, 20, "error", "costs.torque.weight", "must be >= 0, got number -0.5"),
        (5, 13, "error", "costs.foot_clearance.weight", "must be >= 0"),
    ],
    "duplicate_key.yaml": [(6, 3, "error", "robot.kp", "duplicate key 'kp' (first set on line 5)")],
    "alias_bomb.yaml": [(3, 13, "error", "", f"document expands to more than {MAX_NODES} values")],
    "empty.yaml": [(1, 1, "error", "", "file is empty")],
    "not_mapping.yaml": [(1, 1, "error", "", "the top level must be a mapping of spec keys")],
    "many.yaml": [
        (2, 7, "error", "name", "'many problems' does not match the pattern"),
        (3, 13, "error", "robot.kp", "must be > 0, got number -40"),
        (4, 18, "error", "timing.cpg_dt", "cpg_dt (0.033) must be an integer multiple"),
        (7, 17, "error", "gaits.trot.phase", "expected 4 values (one per leg FR, FL, RR, RL), got 3"),
        (8, 29, "error", "gaits.pace.phase.3", "unexpected character 'z' in phase 'zero'"),
        (11, 28, "error", "bands.1.velocity", "band overlaps band 0 on (0.5, 0.6]"),
        (12, 12, "error", "bands.2.gait", "undefined gait 'bound'"),
        (13, 19, "error", "curriculum.k_d", "must be < 1, got number 1.5"),
        (14, 29, "error", "costs.leg_phase.weight", "must be >= 0, got number -300"),
    ],
    "unused_gait.yaml": [(5, 3, "warning", "gaits.walk", "gait 'walk' is defined but no band uses it")],
    "same_phase.yaml": [
        (5, 21, "warning", "gaits.diagonal.phase", "same phase vector as gait 'trot' (modulo 2π)"),
        (6, 18, "warning", "gaits.pairs.phase", "gait 'pairs' is gait 'trot' with every leg shifted by pi"),
    ],
    "cpg_fast.yaml": [
        (4, 11, "warning", "cpg.period", "shortest CPG period 0.03 s spans only 3 low-level steps of control_dt 0.01 s")
    ],
    "monotone_warnings.yaml": [
        (6, 34, "warning", "policy.high.monotone", "an increasing CPG policy gives a faster command a longer period")
    ],
    "monotone_end_to_end.yaml": [
        (5, 34, "warning", "policy.high.monotone", "an end-to-end controller has no CPG policy")
    ],
    "leg_phase_end_to_end.yaml": [
        (5, 44, "warning", "costs.leg_phase.initial_weight", "an end-to-end controller has no leg-phase term c10")
    ],
    "monotone_low.yaml": [(6, 33, "error", "policy.low.monotone", "low.monotone must be 'none', not 'decreasing'")],
    "randomization_errors.yaml": [
        (6, 13, "error", "randomization.friction", "range is empty: lower 1.2 must not exceed upper 0.4"),
        (7, 21, "error", "randomization.trunk_mass_scale", "lower bound 0.0 must be above 0"),
        (8, 16, "error", "randomization.latency.1", "must be <= 16, got number 40"),
        (9, 39, "error", "randomization.pushes.velocity", "range is empty: lower 0.5 must not exceed upper 0.2"),
    ],
    "randomization_warnings.yaml": [
        (6, 13, "warning", "randomization.friction", "[0.9, 1.2] leaves out the nominal robot's 0.8"),
        (7, 12, "warning", "randomization.latency", "up to 6 physics steps is more than one control step (4 physics"),
        (8, 22, "warning", "randomization.pushes.interval", "pushes every 4 s never happen"),
    ],
}


def test_every_fixture_has_expectations():
    assert sorted(EXPECTED) == sorted(p.name for p in DATA.glob("*.yaml"))


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_lint(name):
    problems = lint_file(DATA / name)
    got = [(p.line, p.column, p.severity, p.field) for p in problems]
    assert got == [e[:4] for e in EXPECTED[name]], "\n".join(p.render(True) for p in problems)
    for problem, expected in zip(problems, EXPECTED[name]):
        assert expected[4] in problem.message
        assert problem.path == str(DATA / name)


@pytest.mark.parametrize("name", sorted(n for n, e in EXPECTED.items() if any(p[2] == "error" for p in e)))
def test_errors_raise_spec_error_with_the_same_problems(name):
    with pytest.raises(SpecError) as info:
        load_spec(DATA / name)
    assert info.value.problems == lint_file(DATA / name)


def test_lint_paths_walks_folders_sorted(tmp_path):
    (tmp_path / "sub").mkdir()
    for rel in ("b.yaml", "a.yml", "sub/c.yaml", "notes.txt"):
        (tmp_path / rel).write_text("name: [x\n")
    files = [p.path for p in lint_paths([tmp_path])]
    assert files == [str(tmp_path / "a.yml"), str(tmp_path / "b.yaml"), str(tmp_path / "sub" / "c.yaml")]


# --------------------------------------------------------------------------- malformed files
def _problems_of(tmp_path, content: bytes | str) -> list:
    path = tmp_path / "spec.yaml"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(SpecError) as info:
        load_spec(path)
    return info.value.problems


def _where(problems) -> list[tuple]:
    return [(p.line, p.column, p.field, p.message) for p in problems]


def test_not_utf8(tmp_path):
    [(line, column, field, message)] = _where(_problems_of(tmp_path, b"name: x\ndescription: caf\xe9\n"))
    assert (line, column, field) == (2, 17, "")
    assert "not UTF-8 text: byte 0xe9" in message


def test_binary(tmp_path):
    [(line, column, _, message)] = _where(_problems_of(tmp_path, b"name: x\n\x00\x01\x02"))
    assert (line, column) == (2, 1) and "U+0000 is not allowed" in message


def test_deeply_nested(tmp_path):
    [(line, column, _, message)] = _where(_problems_of(tmp_path, "name: " + "[" * 100 + "]" * 100))
    assert (line, column) == (1, 39) and "nested more than 32 levels" in message
    # Deeper than Python's recursion limit: PyYAML's composer gives up, we report it.
    [(line, _, _, message)] = _where(_problems_of(tmp_path, "a: " + "{b: " * 3000 + "}" * 3000))
    assert line == 1 and "nested too deeply" in message


def test_huge_numbers(tmp_path):
    text = (
        "name: x\nseed: " + "9" * 5000 + "\n"
        "robot: {kp: " + "9" * 400 + ", kd: 1e999}\n"  # 1e999 is a string to YAML 1.1, inf to pydantic
        "gaits: {t: {phase: [0, 0, 0, 0]}}\n"
    )
    assert _where(_problems_of(tmp_path, text)) == [
        (2, 7, "seed", "integer with 5000 digits is too large"),
        (3, 13, "robot.kp", "number 99999999999999999999... is too large"),
        (3, 419, "robot.kd", "must be a finite number, got string '1e999'"),
    ]


def test_recursive_alias(tmp_path):
    assert _where(_problems_of(tmp_path, "name: x\ngaits: &g {trot: *g}\n")) == [
        (2, 8, "gaits.trot", "recursive alias: a value contains itself")
    ]


def test_aliases_and_merge_keys_are_fine():
    spec = spec_from_yaml(
        "name: x\n"
        "gaits:\n"
        "  trot: &trot {phase: [pi, 0, 0, pi], description: diagonal}\n"
        "  pace: {<<: *trot, phase: [pi, 0, pi, 0]}\n"
        "bands: [{gait: trot, velocity: &low [0.1, 0.5]}, {gait: pace, velocity: [0.5, 1.5]}]\n"
    )
    assert spec.gaits["pace"].description == "diagonal"
    assert spec.gaits["pace"].phase == spec_from_yaml("name: y\ngaits: {p: {phase: [pi, 0, pi, 0]}}").gaits["p"].phase
    assert spec.bands[0].velocity == (0.1, 0.5)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("name: x\n---\nname: y\n", (2, 1, "", "expected a single document")),
        ("name: !!python/object:os.system x\n", (1, 7, "name", "could not determine a constructor")),
        ("name: x\ndescription: 2024-13-40\n", (2, 14, "description", "cannot read '2024-13-40' as timestamp")),
        ("name: x\ngaits: !!set {a, b}\n", (2, 8, "gaits", "unsupported YAML tag '!!set'")),
        ("just words", (1, 1, "", "got the single value 'just words'")),
    ],
)
def test_yaml_oddities(tmp_path, text, expected):
    [(line, column, field, message)] = _where(_problems_of(tmp_path, text))
    assert (line, column, field) == expected[:3]
    assert expected[3] in message


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(SpecError, match="No such file or directory"):
        load_spec(tmp_path / "nope.yaml")
    with pytest.raises(SpecError, match="Is a directory"):
        load_spec(tmp_path)


def test_too_large(tmp_path):
    [(_, _, _, message)] = _where(_problems_of(tmp_path, "# " + "x" * 300_000))
    assert "larger than 256 KiB" in message


def test_problems_after_the_bands_are_reported_too():
    # The model stops at its first whole-spec rule; the linter reports the bands and the rollout length.
    text = (
        "name: x\ntrain: {rollout_steps: 7}\ngaits: {trot: {phase: [pi, 0, 0, pi]}}\n"
        "bands: [{gait: trot, velocity: [0.1, 1.4]}]\n"
    )
    with pytest.raises(SpecError) as info:
        spec_from_yaml(text)
    assert _where(info.value.problems) == [
        (
            2,
            24,
            "train.rollout_steps",
            "train.rollout_steps (7) must be a multiple of the CPG decimation cpg_dt/control_dt (5)",
        ),
        (4, 32, "bands.0.velocity", "highest band ends at 1.4, command range at 1.5"),
    ]


# --------------------------------------------------------------------------- the CLI
def _run(*args: str):
    return CliRunner().invoke(app, ["validate", *args])


def test_cli_text_output():
    result = _run(str(DATA / "curriculum.yaml"), str(DATA / "unused_gait.yaml"))
    assert result.exit_code == 1
    assert result.output.splitlines() == [
        f"{DATA / 'curriculum.yaml'}:3:9: error: curriculum.k_c0: must be > 0, got number 0",
        f"{DATA / 'curriculum.yaml'}:4:8: error: curriculum.k_d: must be < 1, got number 1.0",
        f"{DATA / 'unused_gait.yaml'}:5:3: warning: gaits.walk: gait 'walk' is defined but no band uses it",
        "2 files checked: 2 errors, 1 warning",
    ]


def test_cli_json_output():
    result = _run("--format", "json", str(DATA / "rates.yaml"))
    assert result.exit_code == 1
    assert json.loads(result.output) == [
        {
            "path": str(DATA / "rates.yaml"),
            "line": 5,
            "column": 11,
            "field": "timing.cpg_dt",
            "message": "cpg_dt (0.035) must be an integer multiple of control_dt (0.01)",
            "severity": "error",
        }
    ]


def test_cli_warnings_pass_unless_strict():
    assert _run(str(DATA / "cpg_fast.yaml")).exit_code == 0
    assert _run("--strict", str(DATA / "cpg_fast.yaml")).exit_code == 1
    assert _run("--strict", str(ROOT / "specs")).exit_code == 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["no/such/spec.yaml"], "no such file or folder: no/such/spec.yaml"),
        (["--format", "xml", "specs"], "--format must be 'text' or 'json', got 'xml'"),
        ([], "give at least one spec file or folder"),
    ],
)
def test_cli_usage_errors(args, message):
    result = _run(*args)
    assert result.exit_code == 2
    assert result.output.strip() == f"hgait validate: error: {message}"
    assert result.exception is None or isinstance(result.exception, SystemExit)
