"""What every command shares: one-line error messages and exit codes instead of tracebacks."""

from __future__ import annotations

import importlib
import math
import os
import signal
import tempfile
import threading
from pathlib import Path
from typing import Annotated, NoReturn, Optional

import typer
from rich.console import Console

USAGE = 2  # a bad flag, a missing file, an invalid spec or checkpoint
FAILURE = 1  # the run itself failed
INTERRUPTED = 130  # Ctrl-C (128 + SIGINT)

err = Console(stderr=True, highlight=False, soft_wrap=True)  # the terminal wraps: a path in a message stays one piece


def fail(message: str, code: int = USAGE) -> NoReturn:
    err.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(code)


def load_spec_or_exit(path: Path):
    from gaitspec.io import SpecError, load_spec

    try:
        return load_spec(path)
    except SpecError as exc:
        fail(f"invalid spec\n{exc}")


# the --set of hgait train, bench and experiment, repeatable: FIELD=VALUE with the spec's dotted field paths
SpecOverrides = Annotated[
    Optional[list[str]],
    typer.Option(
        "--set",
        metavar="FIELD=VALUE",
        help="override a spec field, e.g. --set ppo.epochs=8 --set policy.high.init_std=0.3 (repeatable)",
    ),
]


def apply_overrides_or_exit(spec, overrides: list[str] | None):
    """The spec with ``--set``'s overrides applied; a bad one exits with the field's message."""
    from gaitspec.overrides import OverrideError, apply_overrides

    try:
        return apply_overrides(spec, overrides or [])
    except OverrideError as exc:
        fail(str(exc))


def resolve_device_or_exit(name: str) -> str:
    from hgait_warp.sim.device import resolve_device

    try:
        return resolve_device(name)
    except (ValueError, RuntimeError) as exc:
        fail(f"--device {name}: {exc}")


def check_number(
    option: str, value: float | None, lo: float | None = None, hi: float | None = None, lo_open: bool = False
) -> None:
    """Exit 2 unless ``value`` (None: not given) is a finite number in [lo, hi] ((lo, hi] with ``lo_open``):
    typer's ``min``/``max`` let ``inf`` and ``nan`` through."""
    if value is None:
        return
    low = "" if lo is None else f" {'>' if lo_open else '>='} {lo:g}"
    high = "" if hi is None else f" <= {hi:g}"
    bad = not math.isfinite(value) or (lo is not None and (value <= lo if lo_open else value < lo))
    if bad or (hi is not None and value > hi):
        fail(f"{option} {value:g}: must be a finite number{low}{' and' if low and high else ''}{high}")


MAX_COMMAND = 10.0  # m/s: several times what a Laikago can run


def parse_commands(option: str, text: str) -> list[float]:
    """Comma-separated command velocities (m/s); exit 2 unless each is a finite number in (0, MAX_COMMAND]."""
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        fail(f"{option} {text!r}: expected comma-separated velocities such as 0.3,0.6,0.9")
    if not values or not all(math.isfinite(v) and 0 < v <= MAX_COMMAND for v in values):
        fail(f"{option} {text!r}: every command velocity must be a finite number in (0, {MAX_COMMAND:g}] m/s")
    return values


def fmt(value, spec: str) -> str:
    """``value`` formatted by ``spec``, or a dash where there is none."""
    return "—" if value is None else format(value, spec)


def check_output_file(option: str, path: Path, force: bool = True) -> None:
    """Exit 2 before any work if ``path`` cannot be written: a folder, a file that exists (unless
    ``force``), a parent that is a file or is not writable. Creates the missing parent folders."""
    path = Path(path)
    if path.is_dir():
        fail(f"{option} {path}: is a folder; give a file path")
    if path.exists() and not force:
        fail(f"{option} {path}: exists; pass --force to replace it (or give another --out)")
    if path.exists() and not os.access(path, os.W_OK):
        fail(f"{option} {path}: not writable")
    check_output_dir(option, path.parent, what=f"{path}'s folder")


def check_output_dir(option: str, folder: Path, what: str | None = None) -> None:
    """Exit 2 before any work unless ``folder`` is (or can be made) a folder this process can write in."""
    folder = Path(folder)
    what = what or str(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except FileExistsError:
        fail(f"{option}: {what} is a file, not a folder")
    except OSError as exc:
        fail(f"{option}: cannot write in {what} ({exc.strerror or exc})")


def load_heavy_modules() -> None:
    """Import torch, Warp and MuJoCo Warp with Ctrl-C held until they are in: an import cut short leaves
    a half-made module behind (a later import of it fails with a traceback), and torch's own import can
    swallow the KeyboardInterrupt. A Ctrl-C meanwhile is raised as soon as they are loaded (seconds)."""
    modules = ("torch", "warp", "mujoco_warp")
    if threading.current_thread() is not threading.main_thread():  # only the main thread gets signals
        for name in modules:
            importlib.import_module(name)
        return
    pressed: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, _frame: pressed.append(signum))
    try:
        for name in modules:
            importlib.import_module(name)
    finally:
        signal.signal(signal.SIGINT, previous)
    if pressed:
        raise KeyboardInterrupt
