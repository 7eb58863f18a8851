"""``path.to.field=value`` overrides of a spec, as ``hgait train --set`` takes them (for sweeps).

The value is read as YAML (``8``, ``true``, ``[256, 256]``, ``{mode: smooth}``), the spec re-validated
as a whole, and every problem names the override and the field.
"""

from __future__ import annotations

from collections.abc import Sequence

import yaml
from pydantic import ValidationError

from gaitspec.io import error_messages
from gaitspec.models import GaitSpec


class OverrideError(ValueError):
    """An override that is malformed or makes the spec invalid."""


def _parse(text: str) -> tuple[list[str], object]:
    path, sep, raw = text.partition("=")
    keys = path.strip().split(".")
    if not sep or not all(k.strip() for k in keys):
        raise OverrideError(f"--set {text}: expected FIELD=VALUE with a dotted field, e.g. ppo.epochs=8")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise OverrideError(f"--set {text}: the value is not valid YAML ({exc.problem})") from None
    return [k.strip() for k in keys], value


def _assign(data: dict, keys: list[str], value: object, text: str) -> None:
    node: object = data
    for depth, key in enumerate(keys[:-1]):
        child = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, list) and key.isdigit() and int(key) < len(node):
            child = node[int(key)]
        if not isinstance(child, (dict, list)):
            where = ".".join(keys[: depth + 1])
            raise OverrideError(f"--set {text}: {where} is not a section of the spec that holds fields")
        node = child
    last = keys[-1]
    if isinstance(node, list):
        if not (last.isdigit() and int(last) < len(node)):
            raise OverrideError(f"--set {text}: {'.'.join(keys[:-1])} has {len(node)} entries; index {last} is not one")
        node[int(last)] = value
    else:
        node[last] = value


def apply_overrides(spec: GaitSpec, overrides: Sequence[str]) -> GaitSpec:
    """``spec`` with every ``FIELD=VALUE`` of ``overrides`` applied in order, validated as one spec."""
    if not overrides:
        return spec
    data = spec.model_dump()
    for text in overrides:
        keys, value = _parse(text)
        _assign(data, keys, value, text)
    try:
        return GaitSpec.model_validate(data)
    except ValidationError as exc:
        raise OverrideError(f"--set {' '.join(overrides)}: {'; '.join(error_messages(exc))}") from None
