"""``hgait validate`` and ``hgait schema``: checking specs needs only gaitspec (no Warp, MuJoCo or torch)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Annotated, NoReturn, Optional

import typer

from gaitspec.lint import lint_file, spec_files
from gaitspec.models import GaitSpec

FORMATS = ("text", "json")


def _usage_error(message: str) -> NoReturn:
    typer.echo(f"hgait validate: error: {message}", err=True)
    raise typer.Exit(2)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def validate(
    paths: Annotated[
        Optional[list[Path]],
        typer.Argument(help="Spec files, or folders to search for *.yaml / *.yml.", show_default=False),
    ] = None,
    strict: Annotated[bool, typer.Option("--strict", help="Fail on warnings too.")] = False,
    format: Annotated[str, typer.Option("--format", help="Output: text (one line per problem) or json.")] = "text",
) -> None:
    """Check gait specs: every problem with its file, line, column and field. Exit 1 on any error."""
    # Checked here rather than by typer, so that a usage error is one line on stderr.
    if format not in FORMATS:
        _usage_error(f"--format must be 'text' or 'json', got {format!r}")
    if not paths:
        _usage_error("give at least one spec file or folder")
    for path in paths:
        if not path.exists():
            _usage_error(f"no such file or folder: {path}")

    files = spec_files(paths)
    problems = [p for f in files for p in lint_file(f)]
    errors = sum(p.severity == "error" for p in problems)
    warnings = len(problems) - errors

    if format == "json":
        typer.echo(json.dumps([dataclasses.asdict(p) for p in problems], indent=2))
    else:
        for problem in problems:
            typer.echo(problem.render(with_severity=True))
        typer.echo(f"{_plural(len(files), 'file')} checked: {_plural(errors, 'error')}, {_plural(warnings, 'warning')}")
    if errors or (strict and warnings):
        raise typer.Exit(1)


def schema() -> None:
    """Print the JSON Schema of a gait spec, for editors to complete and check spec files."""
    document = {"$schema": "https://json-schema.org/draft/2020-12/schema", **GaitSpec.model_json_schema()}
    typer.echo(json.dumps(document, indent=2))
