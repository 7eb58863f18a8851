"""What every command shares: one-line error messages and exit codes instead of tracebacks."""

from __future__ import annotations

from pathlib import Path
from typing import NoReturn

import typer
from rich.console import Console

USAGE = 2  # a bad flag, a missing file, an invalid spec or checkpoint
FAILURE = 1  # the run itself failed
INTERRUPTED = 130  # Ctrl-C (128 + SIGINT)

err = Console(stderr=True, highlight=False)


def fail(message: str, code: int = USAGE) -> NoReturn:
    err.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(code)


def load_spec_or_exit(path: Path):
    from gaitspec.io import SpecError, load_spec

    try:
        return load_spec(path)
    except SpecError as exc:
        fail(f"invalid spec\n{exc}")


def resolve_device_or_exit(name: str) -> str:
    from hgait_warp.device import resolve_device

    try:
        return resolve_device(name)
    except (ValueError, RuntimeError) as exc:
        fail(f"--device {name}: {exc}")
