"""YAML nodes with the marks of where they were written: problems located at a line and column, the map
from field paths to nodes, and the builder that turns composed nodes into plain data.

Building the data ourselves instead of letting PyYAML construct the document is where duplicate keys,
alias bombs, deep nesting and unreadable scalars become located problems rather than silent
overwrites or exceptions.
"""

from __future__ import annotations

import typing
from dataclasses import dataclass
from typing import Literal

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

MAX_NODES = 10_000  # values after alias expansion: stops "billion laughs" documents early
MAX_DEPTH = 32  # a spec nests 4 levels deep; this also keeps our own recursion shallow

Severity = Literal["error", "warning"]
Loc = tuple[str | int, ...]

TAG = "tag:yaml.org,2002:"
_DEFAULT_COLLECTION_TAGS = {TAG + "map", TAG + "seq"}


@dataclass(frozen=True)
class Problem:
    """One thing wrong (or suspicious) in a spec file, at a 1-based line and column."""

    path: str
    line: int
    column: int
    field: str  # dotted path such as ``gaits.trot.phase`` or ``bands.1.velocity``; "" when unknown
    message: str
    severity: Severity = "error"

    def render(self, with_severity: bool = False) -> str:
        parts = [f"{self.path}:{self.line}:{self.column}"]
        if with_severity:
            parts.append(self.severity)
        if self.field:
            parts.append(self.field)
        parts.append(self.message)
        return ": ".join(parts)


class SpecError(Exception):
    """A spec that cannot be loaded; ``problems`` lists everything found wrong with it."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(p.render() for p in self.problems))


def at(source: str, mark: yaml.Mark | None, field: str, message: str, severity: Severity = "error") -> Problem:
    line, column = (mark.line + 1, mark.column + 1) if mark is not None else (1, 1)
    return Problem(source, line, column, field, message, severity)


# --------------------------------------------------------------------------- where values were written
class SourceMap:
    """Field path -> the (key node, value node) that wrote it, for one document."""

    def __init__(self, source: str, root: Node):
        self.source = source
        self.nodes: dict[Loc, tuple[Node | None, Node]] = {(): (None, root)}

    def closest(self, loc: Loc) -> tuple[Loc, Node | None, Node, bool]:
        """(loc without pydantic's markers, key node, value node, whether loc is about a key).

        The nodes are those of the deepest prefix of loc written in the document: a missing field
        is reported where its parent mapping starts.
        """
        path: Loc = ()
        kept: list[str | int] = []
        on_document, about_key = True, False
        for seg in loc:
            child = self._child(path, seg) if on_document else None
            if child is not None:
                path = child
            elif isinstance(seg, str) and "[" in seg:  # pydantic's own markers: '[key]', 'list[int]', ...
                about_key = about_key or seg == "[key]"
                continue
            else:
                on_document = False
            kept.append(seg)
        key, node = self.nodes[path]
        return tuple(kept), key, node, about_key

    def _child(self, path: Loc, seg: str | int) -> Loc | None:
        # Mapping keys are stored as strings and sequence items as ints; pydantic may give either.
        for candidate in (path + (seg,), path + (str(seg),)):
            if candidate in self.nodes:
                return candidate
        return None

    def problem(self, loc: Loc, message: str, severity: Severity = "error", at_key: bool = False) -> Problem:
        kept, key, node, about_key = self.closest(loc)
        anchor = key if (at_key or about_key) and key is not None else node
        return at(self.source, anchor.start_mark, ".".join(map(str, kept)), message, severity)


# --------------------------------------------------------------------------- YAML nodes -> data
class Builder:
    """Plain data from composed nodes, recording each value's node and every YAML-level problem."""

    def __init__(self, loader: yaml.SafeLoader, smap: SourceMap):
        self.loader = loader
        self.smap = smap
        self.problems: list[Problem] = []
        self.bad: set[Loc] = set()  # paths already reported here: pydantic's view of them is noise
        self.count = 0
        self.open: set[int] = set()  # collections being built, to catch an alias to an ancestor

    def report(self, path: Loc, mark: yaml.Mark, message: str, skip_below: bool = True) -> None:
        self.problems.append(at(self.smap.source, mark, ".".join(map(str, path)), message))
        if skip_below:
            self.bad.add(path)

    def fatal(self, field: str, node: Node, message: str) -> typing.NoReturn:
        raise SpecError([at(self.smap.source, node.start_mark, field, message)])

    def build(self, node: Node, path: Loc, key: Node | None = None) -> object:
        self.count += 1
        if self.count > MAX_NODES:
            self.fatal("", node, f"document expands to more than {MAX_NODES} values (an alias bomb?)")
        if len(path) > MAX_DEPTH:
            self.fatal("", node, f"document is nested more than {MAX_DEPTH} levels deep")
        self.smap.nodes[path] = (key, node)
        if isinstance(node, ScalarNode):
            return self.scalar(node, path)
        if id(node) in self.open:
            self.fatal(".".join(map(str, path)), node, "recursive alias: a value contains itself")
        if node.tag not in _DEFAULT_COLLECTION_TAGS:
            self.report(path, node.start_mark, f"unsupported YAML tag {node.tag.replace(TAG, '!!')!r}")
        self.open.add(id(node))
        try:
            return self.mapping(node, path) if isinstance(node, MappingNode) else self.sequence(node, path)
        finally:
            self.open.discard(id(node))

    def sequence(self, node: SequenceNode, path: Loc) -> list:
        return [self.build(item, path + (i,)) for i, item in enumerate(node.value)]

    def mapping(self, node: MappingNode, path: Loc) -> dict:
        merged: dict = {}
        explicit: dict = {}
        first_seen: dict[object, Node] = {}
        for key_node, value_node in node.value:
            if key_node.tag == TAG + "merge":
                merged = {**self.merge(value_node, path + ("<<",), key_node), **merged}
                continue
            key = self.key(key_node, path)
            if key is UNREADABLE:
                continue
            if key in first_seen:
                line = first_seen[key].start_mark.line + 1
                message = f"duplicate key {key!r} (first set on line {line})"
                self.report(path + (str(key),), key_node.start_mark, message)
            first_seen[key] = key_node
            explicit[key] = self.build(value_node, path + (str(key),), key_node)
        # YAML merge keys ('<<: *defaults'): keys written in the mapping itself win over merged ones.
        return {**merged, **explicit}

    def merge(self, node: Node, path: Loc, key: Node) -> dict:
        value = self.build(node, path, key)
        sources = value if isinstance(value, list) else [value]
        if not all(isinstance(s, dict) for s in sources):
            self.report(path, node.start_mark, "a '<<' merge takes a mapping or a list of mappings")
            return {}
        result: dict = {}
        for source in reversed(sources):  # the first mapping listed wins
            result.update(source)
        return result

    def key(self, node: Node, path: Loc) -> object:
        # An unreadable key drops its pair, so the rest of the mapping is still checked.
        if not isinstance(node, ScalarNode):
            message = "a mapping key must be a plain value, not a list or mapping"
            self.report(path, node.start_mark, message, skip_below=False)
            return UNREADABLE
        return self.scalar(node, path, skip_below=False)

    def scalar(self, node: ScalarNode, path: Loc, skip_below: bool = True) -> object:
        try:
            # deep=True finishes collection tags written on a scalar (e.g. '!!map x') right here.
            return self.loader.construct_object(node, deep=True)
        except yaml.MarkedYAMLError as e:
            self.report(path, e.problem_mark or node.start_mark, str(e.problem), skip_below)
        except (ValueError, OverflowError) as e:
            # PyYAML lets a few bad scalars through to Python: dates like 2024-13-40, and integers
            # longer than Python's int/str conversion limit.
            if node.tag == TAG + "int":
                self.report(path, node.start_mark, f"integer with {len(node.value)} digits is too large", skip_below)
            else:
                kind = node.tag.replace(TAG, "")
                self.report(path, node.start_mark, f"cannot read {node.value[:40]!r} as {kind}: {e}", skip_below)
        return UNREADABLE


UNREADABLE = object()  # stands for a scalar already reported; pydantic rejects it, and that is skipped
