"""Property tests: whatever a spec file holds, loading it gives a valid spec or a SpecError, and
``hgait validate`` gives exit 0 or 1 with a message, never a traceback."""

from __future__ import annotations

import copy
import math
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from cli.main import app
from gaitspec import GaitSpec
from gaitspec.io import SpecError, dump_spec, load_spec, spec_from_yaml

ROOT = Path(__file__).resolve().parents[1]
# The shipped specs fully resolved: every key present, so mutations reach every field.
SHIPPED = [yaml.safe_load(dump_spec(load_spec(p))) for p in sorted((ROOT / "specs").glob("*.yaml"))]
# Real key names, so that random documents are often spec-shaped enough to reach validation.
FIELD_NAMES = sorted(set(GaitSpec.model_fields) | {"phase", "velocity", "period", "weight", "gait", "trot", "hidden"})

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.sampled_from(["pi", "0.5pi", "3*pi/2", "-pi/4", "(1+1)*pi", "pi)", "1e999", "yes", "~", "hierarchical"]),
)
keys = st.one_of(st.sampled_from(FIELD_NAMES), st.text(min_size=1, max_size=10))
documents = st.recursive(
    scalars,
    lambda children: st.one_of(st.lists(children, max_size=5), st.dictionaries(keys, children, max_size=5)),
    max_leaves=30,
)
# Spec-shaped documents: a mapping of real top-level keys, so that validation runs deep.
spec_like = st.dictionaries(st.sampled_from(FIELD_NAMES), documents, max_size=8).map(lambda d: {"name": "fuzz", **d})
# Text assembled from YAML's own punctuation, to reach the scanner, parser and composer errors.
yaml_pieces = st.lists(
    st.sampled_from(
        [
            "name: x",
            "gaits:",
            "  trot:",
            "    phase: [pi, 0, 0, pi]",
            "- ",
            "  ",
            "[",
            "]",
            "{",
            "}",
            ": ",
            ",",
            "&a ",
            "*a",
            "*b",
            "<<: ",
            "!!set ",
            "!!python/object ",
            "'",
            '"',
            "? ",
            "---",
            "...",
            "#",
            "\t",
            "\n",
            "%YAML 1.1",
            "|",
            ">",
            "0x1F",
            "2024-13-40",
            ".inf",
            ".nan",
            "\x00",
            "\ufeff",
            "\u2028",
        ]
    ),
    max_size=40,
).map("".join)


def _paths(node: object, prefix: tuple = ()) -> list[tuple]:
    """Every key path into a nested document."""
    found = [prefix] if prefix else []
    if isinstance(node, dict):
        for key, value in node.items():
            found += _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            found += _paths(value, prefix + (i,))
    return found


@st.composite
def mutated_specs(draw) -> dict:
    """A shipped spec with one to three keys deleted, values replaced, or keys renamed."""
    doc = copy.deepcopy(draw(st.sampled_from(SHIPPED)))
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        path = draw(st.sampled_from(paths))
        parent = doc
        for seg in path[:-1]:
            parent = parent[seg]
        last = path[-1]
        action = draw(st.sampled_from(["delete", "replace", "rename"]))
        if action == "delete":
            del parent[last]
        elif action == "replace":
            parent[last] = draw(documents)
        elif isinstance(parent, dict):
            parent[draw(keys)] = parent.pop(last)
        else:
            parent.insert(draw(st.integers(0, len(parent))), parent.pop(last))
    return doc


def _dump(doc: object) -> str:
    return yaml.safe_dump(doc, allow_unicode=True, sort_keys=False)


def check_text(text: str | bytes) -> None:
    """The property: a valid spec that round-trips, or a SpecError whose every problem is located."""
    try:
        spec = spec_from_yaml(text)
    except SpecError as e:
        assert e.problems, "a SpecError names at least one problem"
        for p in e.problems:
            assert p.line >= 1 and p.column >= 1 and p.message and p.severity == "error"
        assert str(e)
        return
    assert isinstance(spec, GaitSpec)
    assert spec_from_yaml(dump_spec(spec)) == spec
    assert all(math.isfinite(w) for w in spec.costs.weights())


def check_cli(content: bytes) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.yaml"
        path.write_bytes(content)
        try:
            load_spec(path)
            loads = True
        except SpecError:
            loads = False
        result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert result.exit_code == (0 if loads else 1), result.output
    if not loads:
        assert f"{path}:" in result.output and ": error: " in result.output


@FUZZ
@given(documents)
def test_random_yaml_documents(doc):
    check_text(_dump(doc))


@FUZZ
@given(spec_like)
def test_random_spec_shaped_documents(doc):
    check_text(_dump(doc))


@FUZZ
@given(yaml_pieces)
def test_random_yaml_punctuation(text):
    check_text(text)


@FUZZ
@given(st.binary(max_size=300))
def test_random_bytes(data):
    check_text(data)


@FUZZ
@given(mutated_specs())
def test_mutated_shipped_specs(doc):
    check_text(_dump(doc))


@settings(max_examples=60, deadline=None)
@given(
    st.one_of(
        st.binary(max_size=200),
        mutated_specs().map(lambda d: _dump(d).encode()),
        yaml_pieces.map(str.encode),
    )
)
def test_cli_never_crashes(content):
    check_cli(content)


@pytest.mark.parametrize("doc", SHIPPED, ids=[d["name"] for d in SHIPPED])
def test_unmutated_specs_pass_the_property(doc):
    check_text(_dump(doc))
    check_cli(_dump(doc).encode())
