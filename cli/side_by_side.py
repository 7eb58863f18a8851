"""Runs side by side: several ``hgait`` processes at once on one device (three 8 192-env runs fill an
H100 better than one), each with its own log; and the sweep files that name such runs.

A sweep file has one run per line, ``NAME SPEC [--set FIELD=VALUE] [--seed N] [--num-envs N]``, with
SPEC relative to the file's repository root (or absolute) and ``#`` comments (tools/sweeps/ has ours).
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from cli.common import INTERRUPTED, fail

LINE_OPTIONS = {"--set", "--seed", "--num-envs"}  # hgait train options a line may carry, each with a value
NAME = re.compile(r"[A-Za-z0-9._-]+")


class SweepFileError(ValueError):
    """A sweep file line that names no valid run (the message names file and line)."""


@dataclass
class Run:
    name: str
    spec: Path
    options: list[str] = field(default_factory=list)  # hgait train options of this run alone
    variant: str = ""  # the sweep line a run of several seeds came from (default: its name)

    def __post_init__(self) -> None:
        self.variant = self.variant or self.name


def parse_seeds(text: str) -> list[int]:
    """``1,2,3`` or ``1-5`` (or both, ``1-3,7``) as a list of distinct seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        lo, dash, hi = part.strip().partition("-")
        try:
            span = range(int(lo), int(hi) + 1) if dash else [int(lo)]
        except ValueError:
            raise SweepFileError(f"--seeds {text!r}: expected seeds like 1,2,3 or 1-5") from None
        if not span or min(span) < 0:
            raise SweepFileError(f"--seeds {text!r}: {part.strip()!r} names no seed >= 0")
        seeds += [s for s in span if s not in seeds]
    return seeds


def expand_seeds(runs: list[Run], seeds: list[int]) -> list[Run]:
    """Each run once per seed, named ``NAME-sN``; a line that sets its own --seed is an error."""
    for run in runs:
        if "--seed" in run.options[::2]:
            raise SweepFileError(f"run {run.name!r} sets its own --seed; drop it or --seeds")
    return [
        Run(f"{run.name}-s{seed}", run.spec, [*run.options, "--seed", str(seed)], run.name)
        for run in runs
        for seed in seeds
    ]


def read_sweep_file(path: Path, root: Path | None = None) -> list[Run]:
    """The runs of a sweep file, each checked as far as can be without training: the name, the options,
    and that the spec loads with the line's ``--set`` overrides applied. ``root``: where relative SPEC
    paths start (default: the current directory)."""
    from gaitspec.io import SpecError, load_spec
    from gaitspec.overrides import OverrideError, apply_overrides

    root = Path.cwd() if root is None else root
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise SweepFileError(f"{path}: cannot read it ({exc.strerror})") from None
    runs: list[Run] = []
    for number, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        where = f"{path}:{number}"
        try:
            name, spec, *options = shlex.split(line)
        except ValueError:
            raise SweepFileError(f"{where}: expected NAME SPEC [options], got {line.strip()!r}") from None
        if not NAME.fullmatch(name):
            raise SweepFileError(f"{where}: run name {name!r} may hold only letters, digits, '.', '_' and '-'")
        if name in (run.name for run in runs):
            raise SweepFileError(f"{where}: run name {name!r} is used twice")
        if len(options) % 2 or not set(options[::2]) <= LINE_OPTIONS:
            raise SweepFileError(f"{where}: options must be pairs of {', '.join(sorted(LINE_OPTIONS))} and a value")
        for flag, value in zip(options[::2], options[1::2]):
            minimum = {"--seed": 0, "--num-envs": 1}.get(flag)
            if minimum is not None and not (value.isdigit() and int(value) >= minimum):
                raise SweepFileError(f"{where}: {flag} {value}: expected a whole number >= {minimum}")
        spec_path = Path(spec) if Path(spec).is_absolute() else root / spec
        try:
            apply_overrides(load_spec(spec_path), [v for f, v in zip(options[::2], options[1::2]) if f == "--set"])
        except (SpecError, OverrideError) as exc:
            raise SweepFileError(f"{where}: {exc}") from None
        runs.append(Run(name, spec_path, options))
    if not runs:
        raise SweepFileError(f"{path}: no runs in it")
    return runs


def hgait_command(*args: str) -> list[str]:
    """The command line of an ``hgait`` process, with this interpreter (the one that has hgait)."""
    return [sys.executable, "-m", "cli", *args]


def run_side_by_side(commands: dict[str, list[str]], logs: dict[str, Path]) -> list[str]:
    """Start every command at once, each writing to its log, and wait for all; returns the names of those
    that failed. Ctrl-C reaches the children too (one process group), and ``hgait train`` saves on it."""
    procs = {}
    for name, command in commands.items():
        logs[name].parent.mkdir(parents=True, exist_ok=True)
        with logs[name].open("w") as log:
            procs[name] = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        return [name for name, proc in procs.items() if proc.wait() != 0]
    except KeyboardInterrupt:
        for proc in procs.values():  # they had the Ctrl-C too: let them save and end
            proc.wait()
        fail(
            f"interrupted; {', '.join(procs)} saved what they had (logs: {', '.join(map(str, logs.values()))})",
            INTERRUPTED,
        )
