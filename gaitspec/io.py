"""Reading and writing gait specs as YAML, with every problem located at its line and column.

A file is first composed into YAML nodes (PyYAML's SafeLoader), so that each value keeps the mark of
where it was written. We turn the nodes into plain data ourselves instead of letting PyYAML construct
the document (gaitspec.yaml_source). Pydantic then validates the data and
each of its errors is mapped back to the closest node of the document.
"""

from __future__ import annotations

import difflib
import os
import re
import types
import typing
from pathlib import Path
from typing import Annotated, Union

import yaml
from pydantic import BaseModel, ValidationError
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from gaitspec.models import LEGS, Band, Command, GaitSpec, band_problems
from gaitspec.yaml_source import TAG, Builder, Loc, Problem, SourceMap, SpecError, at

MAX_BYTES = 256 * 1024  # a fully resolved spec is about 3 KB; nothing this large is a spec
_TOO_LARGE = f"{MAX_BYTES // 1024} KiB; a spec is a few KB of YAML"
_TUPLE_HINTS = {
    "phase": " (one per leg " + ", ".join(LEGS) + ")",
    "leg_order": " (" + ", ".join(LEGS) + ")",
    "velocity": " (lower, upper)",
    "period": " (lower, upper)",
}
_ALIASES = {"lr": "learning_rate"}  # names other trainers use for a field, too far apart for difflib
_BOUNDS = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}
_NOUNS = {
    "float": "a number",
    "int": "an integer",
    "string": "a string",
    "bool": "true or false",
    "list": "a list",
    "dict": "a mapping",
    "model": "a mapping",
}


# --------------------------------------------------------------------------- the declared types
def _unwrap(ann: object) -> object:
    """The type under ``Annotated[...]`` and ``X | None``."""
    while True:
        origin = typing.get_origin(ann)
        if origin is Annotated:
            ann = typing.get_args(ann)[0]
        elif origin in (Union, types.UnionType):
            args = [a for a in typing.get_args(ann) if a is not type(None)]
            if len(args) != 1:
                return ann
            ann = args[0]
        else:
            return ann


def _annotation_at(loc: Loc) -> object | None:
    """The declared type of the value at loc in a GaitSpec, or None if loc names no field."""
    ann: object = GaitSpec
    for seg in loc:
        ann = _unwrap(ann)
        origin, args = typing.get_origin(ann), typing.get_args(ann)
        if origin is dict:
            ann = args[1]
        elif origin is list and isinstance(seg, int):
            ann = args[0]
        elif origin is tuple and isinstance(seg, int):
            if len(args) == 2 and args[1] is Ellipsis:
                ann = args[0]
            elif 0 <= seg < len(args):
                ann = args[seg]
            else:
                return None
        elif origin is None and isinstance(ann, type) and issubclass(ann, BaseModel):
            field = ann.model_fields.get(seg) if isinstance(seg, str) else None
            if field is None:
                return None
            ann = field.annotation
        else:
            return None
    return ann


def _model_fields_at(loc: Loc) -> list[str]:
    ann = _unwrap(_annotation_at(loc))
    if typing.get_origin(ann) is None and isinstance(ann, type) and issubclass(ann, BaseModel):
        return list(ann.model_fields)
    return []


def _fixed_tuple_length(loc: Loc) -> int | None:
    ann = _unwrap(_annotation_at(loc))
    if typing.get_origin(ann) is not tuple:
        return None
    args = typing.get_args(ann)
    return None if len(args) == 2 and args[1] is Ellipsis else len(args)


# --------------------------------------------------------------------------- pydantic errors -> problems
def _describe(value: object) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, (int, float)):
        text = repr(value)
        return f"number {text if len(text) <= 24 else text[:20] + '...'}"
    if isinstance(value, str):
        return f"string {value if len(value) <= 40 else value[:37] + '...'!r}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


def _named_field(loc: Loc, message: str) -> Loc:
    """A model validator's error is about the whole model; point it at the field its message names first
    (``cpg_dt (0.03) must be ...``, ``... needs at least one gait in 'gaits'``, ``train.rollout_steps``)."""
    fields = _model_fields_at(loc)
    words = [message.split(" ", 1)[0].rstrip(":,"), *re.findall(r"'([A-Za-z_][\w.]*)'", message)]
    for word in words:
        sub = tuple(word.split("."))
        if sub[0] in fields and _annotation_at(loc + sub) is not None:
            return loc + sub
    return loc


def _translate(err: dict, loc: Loc, about_key: bool) -> tuple[Loc, str]:
    """(field path, message) for one pydantic error, in words a spec author can act on."""
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "missing" and loc and isinstance(loc[-1], int) and _fixed_tuple_length(loc[:-1]):
        loc, kind, ctx = loc[:-1], "too_short", {"actual_length": len(value) if isinstance(value, list) else 0}
    length = _fixed_tuple_length(loc) if kind in ("too_short", "too_long", "tuple_type") else None
    hint = _TUPLE_HINTS.get(str(loc[-1]), "") if loc else ""
    if length is not None and kind == "tuple_type":
        return loc, f"expected a list of {length} values{hint}, got {_describe(value)}"
    if length is not None:
        return loc, f"expected {length} values{hint}, got {ctx['actual_length']}"
    if kind == "missing":
        return loc, f"required key {loc[-1]!r} is missing"
    if kind == "extra_forbidden":
        known = _model_fields_at(loc[:-1])
        close = [n for n in (_ALIASES.get(str(loc[-1])),) if n in known] or difflib.get_close_matches(
            str(loc[-1]), known, n=1
        )
        tail = f"did you mean {close[0]!r}?" if close else "expected one of: " + ", ".join(known)
        return loc, f"unknown key {loc[-1]!r}; {tail}"
    if kind == "value_error":
        message = err["msg"].removeprefix("Value error, ")
        if message == "must be a finite number":  # models._finite does not say what it got
            message += f", got {_describe(value)}"
        named = _named_field(loc, message)
        # "field: what is wrong" names its field once: the problem's field says it already
        return named, message.removeprefix(".".join(map(str, named)) + ": ")
    if kind == "literal_error":
        return loc, f"must be {ctx['expected']}, got {_describe(value)}"
    if kind in _BOUNDS:
        bound = next(iter(ctx.values()))
        return loc, f"must be {_BOUNDS[kind]} {bound}, got {_describe(value)}"
    if kind == "string_pattern_mismatch" and about_key and loc[:1] == ("gaits",):
        return loc, f"gait name {value!r} must be an identifier (letters, digits and _, not starting with a digit)"
    if kind == "string_pattern_mismatch":
        return loc, f"{value!r} does not match the pattern {ctx['pattern']}"
    if kind == "invalid_key":
        return loc, f"a key must be a name, got {_describe(value)}"
    if kind == "int_from_float":
        return loc, f"expected an integer, got {_describe(value)}"
    if kind == "float_type" and isinstance(value, int) and not isinstance(value, bool):
        return loc, f"{_describe(value)} is too large"
    if kind.endswith(("_type", "_parsing")) and kind.split("_")[0] in _NOUNS:
        return loc, f"expected {_NOUNS[kind.split('_')[0]]}, got {_describe(value)}"
    return loc, err["msg"]


def _under(loc: Loc, paths: set[Loc]) -> bool:
    text = tuple(map(str, loc))
    return any(text[: len(p)] == tuple(map(str, p)) for p in paths)


def _bool_problems(smap: SourceMap) -> list[tuple[Loc, str]]:
    """Pydantic quietly reads booleans as 0/1 where numbers belong, and YAML reads ``no``, ``off`` and
    ``yes`` as booleans: ``kd: no`` would mean kd = 0."""
    found = []
    for loc, (_, node) in smap.nodes.items():
        if isinstance(node, ScalarNode) and node.tag == TAG + "bool" and _unwrap(_annotation_at(loc)) in (int, float):
            why = "" if node.value.lower() in ("true", "false") else " (YAML reads yes/no/on/off as booleans)"
            found.append((loc, f"expected a number, got boolean {node.value!r}{why}"))
    return found


def _band_problems(data: dict, smap: SourceMap) -> list[Problem]:
    """The model checks the bands as a whole and raises one root error; run the same checks
    (``models.band_problems``) on the separately validated parts so each problem points at its band."""
    bands, gaits = data.get("bands"), data.get("gaits", {})
    if not isinstance(bands, list) or not bands or not isinstance(gaits, dict):
        return []
    try:
        spec = GaitSpec.model_construct(
            command=Command.model_validate(data.get("command", {})),
            bands=[Band.model_validate(b) for b in bands],
            gaits={str(name): gait for name, gait in gaits.items()},  # only the names matter here
        )
    except ValidationError:  # a broken band or command is reported field by field already
        return []
    return [smap.problem(loc, message) for loc, message in band_problems(spec)]


def _rules_after_bands(data: dict, smap: SourceMap) -> list[Problem]:
    """The model stops at its first failing whole-spec rule. With the band errors reported, validate once
    more with one band that tiles the command range, to report the rules checked after the bands too."""
    gaits = list(data.get("gaits") or {})
    velocity = list(Command.model_validate(data.get("command", {})).velocity)
    patched = {**data, "bands": [{"gait": gaits[0], "velocity": velocity}] if gaits else []}
    try:
        GaitSpec.model_validate(patched)
    except ValidationError as e:
        return [_problem(err, smap) for err in e.errors(include_url=False) if err["loc"] == ()]
    return []


def error_messages(exc: ValidationError) -> list[str]:
    """``field.path: message`` for each error of validating a whole spec (no source text: ``--set``),
    in the words ``hgait validate`` uses (``unknown key 'epoch'; did you mean 'epochs'?``)."""
    out = []
    for err in exc.errors(include_url=False):
        loc, message = _translate(err, tuple(err["loc"]), False)
        out.append(f"{'.'.join(map(str, loc)) or 'spec'}: {message}")
    return out


def _problem(err: dict, smap: SourceMap) -> Problem:
    kept, _, _, about_key = smap.closest(err["loc"])
    loc, message = _translate(err, kept, about_key)
    return smap.problem(loc, message, at_key=err["type"] in ("extra_forbidden", "invalid_key") or about_key)


def _validate(data: dict, smap: SourceMap, bad: set[Loc]) -> tuple[GaitSpec | None, list[Problem]]:
    try:
        return GaitSpec.model_validate(data), []
    except ValidationError as e:
        errors = e.errors(include_url=False)
    bands = _band_problems(data, smap)
    band_summary = "; ".join(p.message for p in bands)
    problems = list(bands)
    for err in errors:
        if err["loc"] == () and bands and err["msg"].removeprefix("Value error, ") == band_summary:
            problems += _rules_after_bands(data, smap)
            continue
        if _under(smap.closest(err["loc"])[0], bad):
            continue
        problem = _problem(err, smap)
        # Without a 'bands' key the model makes one from the command range: its errors are the command's.
        if "bands" not in data and problem.field.startswith("bands."):
            continue
        problems.append(problem)
    return None, problems


# --------------------------------------------------------------------------- text -> spec
def _decode(data: bytes, source: str) -> str:
    if len(data) > MAX_BYTES:
        raise SpecError([Problem(source, 1, 1, "", f"file is larger than {_TOO_LARGE}")])
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        column = e.start - (data.rfind(b"\n", 0, e.start) + 1) + 1
        message = f"not UTF-8 text: byte 0x{data[e.start]:02x} cannot be decoded (a spec is a UTF-8 YAML file)"
        raise SpecError([Problem(source, line, column, "", message)]) from None


def _compose(text: str, source: str) -> tuple[yaml.SafeLoader, Node | None]:
    loader = None
    try:
        loader = yaml.SafeLoader(text)
        return loader, loader.get_single_node()
    except yaml.MarkedYAMLError as e:
        message = str(e.problem)
        if e.context:
            where = f" on line {e.context_mark.line + 1}" if e.context_mark else ""
            message = f"{e.context}{where}: {message}"
        raise SpecError([at(source, e.problem_mark, "", f"YAML syntax error: {message}")]) from None
    except yaml.reader.ReaderError as e:
        before = text[: e.position]
        line, column = before.count("\n") + 1, len(before) - (before.rfind("\n") + 1) + 1
        message = f"character U+{e.character:04X} is not allowed in YAML ({e.reason})"
        raise SpecError([Problem(source, line, column, "", message)]) from None
    except RecursionError:
        mark = loader.get_mark() if loader is not None else None
        raise SpecError([at(source, mark, "", "document is nested too deeply")]) from None


def _load(text: str | bytes, source: str) -> tuple[GaitSpec, SourceMap]:
    if isinstance(text, bytes):
        text = _decode(text, source)
    elif len(text) > MAX_BYTES:
        raise SpecError([Problem(source, 1, 1, "", f"text is larger than {_TOO_LARGE}")])
    loader, root = _compose(text, source)
    try:
        if root is None:
            raise SpecError([Problem(source, 1, 1, "", "file is empty; a spec needs at least a 'name'")])
        if not isinstance(root, MappingNode):
            kind = "a list" if isinstance(root, SequenceNode) else f"the single value {root.value[:40]!r}"
            message = f"the top level must be a mapping of spec keys (name, gaits, bands, ...), got {kind}"
            raise SpecError([at(source, root.start_mark, "", message)])
        smap = SourceMap(source, root)
        builder = Builder(loader, smap)
        data = builder.build(root, ())
        problems = list(builder.problems)
        for loc, message in _bool_problems(smap):
            problems.append(smap.problem(loc, message))
            builder.bad.add(loc)
        spec, invalid = _validate(data, smap, builder.bad)
    finally:
        loader.dispose()
    problems = sorted(dict.fromkeys(problems + invalid), key=lambda p: (p.line, p.column, p.field))
    if problems:
        raise SpecError(problems)
    return spec, smap


def spec_from_yaml(text: str | bytes, source: str = "<string>") -> GaitSpec:
    """The spec written in ``text``; ``source`` names it in problems. Raises SpecError."""
    return _load(text, source)[0]


def load_with_source(path: str | os.PathLike) -> tuple[GaitSpec, SourceMap]:
    """The spec in the file at ``path`` and where each of its values was written. Raises SpecError."""
    source = str(path)
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_BYTES + 1)  # never more: the path may be a huge file or a device
    except OSError as e:
        raise SpecError([Problem(source, 1, 1, "", f"cannot read the file: {e.strerror or e}")]) from None
    return _load(data, source)


def load_spec(path: str | os.PathLike) -> GaitSpec:
    """The spec in the YAML file at ``path``. Raises SpecError listing every problem found."""
    return load_with_source(path)[0]


# --------------------------------------------------------------------------- spec -> text
def dump_spec(spec: GaitSpec) -> str:
    """The full resolved spec (every default written out) as YAML that loads back equal."""
    # Flow style only for collections of scalars: `phase: [pi, 0.0, 0.0, pi]`, the rest as blocks.
    return yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False, allow_unicode=True, default_flow_style=None)


def save_spec(spec: GaitSpec, path: str | os.PathLike) -> None:
    Path(path).write_text(dump_spec(spec), encoding="utf-8")
