"""``hgait validate``'s checks: every load error of a spec, plus warnings for specs that are legal but
probably not what their author meant. Each warning is one small function of (spec, source map)."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable
from pathlib import Path

from gaitspec.io import Problem, SourceMap, SpecError, load_with_source
from gaitspec.models import GaitSpec
from gaitspec.phase import format_phase

MIN_STEPS_PER_CYCLE = 4  # low-level steps per CPG cycle: fewer cannot show swing and stance apart
PHASE_TOL = 1e-9
SPEC_SUFFIXES = (".yaml", ".yml")


def _unused_gaits(spec: GaitSpec, smap: SourceMap) -> list[Problem]:
    used = set(spec.gait_names)
    return [
        smap.problem(("gaits", name), f"gait {name!r} is defined but no band uses it", "warning", at_key=True)
        for name in spec.gaits
        if name not in used
    ]


def _common_shift(a: tuple[float, ...], b: tuple[float, ...]) -> float | None:
    """The shift s with b = a + s (mod 2π) on every leg, or None."""
    # Reduce first: the difference of two huge phases could overflow to inf.
    a, b = ([math.remainder(x, 2 * math.pi) for x in v] for v in (a, b))
    shift = math.remainder(b[0] - a[0], 2 * math.pi)
    if all(abs(math.remainder(y - x - shift, 2 * math.pi)) < PHASE_TOL for x, y in zip(a, b)):
        return shift
    return None


def _radians(x: float) -> str:
    text = format_phase(x)
    return text if isinstance(text, str) else f"{x:.4g} rad"


def _duplicate_gaits(spec: GaitSpec, smap: SourceMap) -> list[Problem]:
    # Only the offsets between legs make a gait: the synchronizer's common phase ψ absorbs a shift of
    # all four, so two gaits that differ by one are the same gait started at another instant.
    problems = []
    names = list(spec.gaits)
    for j, name in enumerate(names):
        for first in names[:j]:
            shift = _common_shift(spec.gaits[first].phase, spec.gaits[name].phase)
            if shift is None:
                continue
            if abs(shift) < PHASE_TOL:
                message = f"gait {name!r} has the same phase vector as gait {first!r} (modulo 2π)"
            else:
                message = (
                    f"gait {name!r} is gait {first!r} with every leg shifted by {_radians(shift % (2 * math.pi))}: "
                    "the same leg pattern, since the CPG's common phase absorbs a shift"
                )
            problems.append(smap.problem(("gaits", name, "phase"), message, "warning"))
            break  # one warning per gait is enough
    return problems


def _cpg_too_fast(spec: GaitSpec, smap: SourceMap) -> list[Problem]:
    if spec.controller != "hierarchical":
        return []
    period_lo, dt = spec.cpg.period[0], spec.timing.control_dt
    steps = period_lo / dt
    if steps >= MIN_STEPS_PER_CYCLE:
        return []
    message = (
        f"the shortest CPG period {period_lo} s spans only {steps:g} low-level steps of control_dt {dt} s "
        f"(fewer than {MIN_STEPS_PER_CYCLE}): the CPG frequency {1 / period_lo:g} Hz is too close to the "
        f"control rate {1 / dt:g} Hz to sample swing and stance"
    )
    return [smap.problem(("cpg", "period"), message, "warning")]


def _cpg_policy_monotone_astray(spec: GaitSpec, smap: SourceMap) -> list[Problem]:
    monotone = spec.policy.high.monotone
    if monotone == "none":
        return []
    if spec.controller != "hierarchical":
        message = "an end-to-end controller has no CPG policy: policy.high.monotone has no effect"
    elif monotone == "increasing":
        message = (
            "an increasing CPG policy gives a faster command a longer period, so a stride's speed falls as the "
            "command rises; 'decreasing' is the direction a gait's period takes with speed"
        )
    else:
        return []
    return [smap.problem(("policy", "high", "monotone"), message, "warning")]


def _leg_phase_ease_astray(spec: GaitSpec, smap: SourceMap) -> list[Problem]:
    if spec.costs.leg_phase.initial_weight is None or spec.controller == "hierarchical":
        return []
    message = "an end-to-end controller has no leg-phase term c10: costs.leg_phase.initial_weight has no effect"
    return [smap.problem(("costs", "leg_phase", "initial_weight"), message, "warning")]


# --------------------------------------------------------------------------- randomization
def _pushes_never_happen(spec: GaitSpec, smap: SourceMap) -> list[Problem]:
    pushes = spec.randomization.pushes
    if pushes is None or pushes.interval < spec.timing.episode_length:
        return []
    message = (
        f"pushes every {pushes.interval:g} s never happen: an episode lasts timing.episode_length "
        f"{spec.timing.episode_length:g} s, and the first push comes {pushes.interval:g} s after its start"
    )
    return [smap.problem(("randomization", "pushes", "interval"), message, "warning")]


def _latency_beyond_a_control_step(spec: GaitSpec, smap: SourceMap) -> list[Problem]:
    late, decimation = spec.randomization.latency[1], spec.timing.decimation
    if late <= decimation:
        return []
    message = (
        f"a latency of up to {late} physics steps is more than one control step ({decimation} physics steps): "
        "a joint target then acts only after the policy has chosen the next"
    )
    return [smap.problem(("randomization", "latency"), message, "warning")]


def _range_excludes_nominal(spec: GaitSpec, smap: SourceMap) -> list[Problem]:
    r = spec.randomization
    nominal = {
        "friction": spec.robot.friction,
        "trunk_mass_scale": 1.0,
        "motor_strength": 1.0,
        "kp_scale": 1.0,
        "kd_scale": 1.0,
    }
    problems = []
    for name, value in nominal.items():
        bounds = getattr(r, name)
        if bounds is not None and not bounds[0] <= value <= bounds[1]:
            message = (
                f"[{bounds[0]:g}, {bounds[1]:g}] leaves out the nominal robot's {value:g}: "
                "the controller never trains on the robot the evaluation's nominal condition runs"
            )
            problems.append(smap.problem(("randomization", name), message, "warning"))
    return problems


CHECKS: tuple[Callable[[GaitSpec, SourceMap], list[Problem]], ...] = (
    _unused_gaits,
    _duplicate_gaits,
    _cpg_too_fast,
    _cpg_policy_monotone_astray,
    _leg_phase_ease_astray,
    _pushes_never_happen,
    _latency_beyond_a_control_step,
    _range_excludes_nominal,
)


def lint_file(path: str | os.PathLike) -> list[Problem]:
    """Every problem of one spec file: its load errors, or else the warnings of CHECKS."""
    try:
        spec, smap = load_with_source(path)
    except SpecError as e:
        return e.problems
    problems = [p for check in CHECKS for p in check(spec, smap)]
    return sorted(problems, key=lambda p: (p.line, p.column, p.field))


def spec_files(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """The files named, and every *.yaml / *.yml file inside the folders named (recursively, sorted)."""
    files: list[Path] = []
    for path in map(Path, paths):
        if path.is_dir():
            files += sorted(p for p in path.rglob("*") if p.suffix in SPEC_SUFFIXES and p.is_file())
        else:
            files.append(path)
    return files


def lint_paths(paths: Iterable[str | os.PathLike]) -> list[Problem]:
    """The problems of every spec file named or found in the folders named, file by file."""
    return [p for f in spec_files(paths) for p in lint_file(f)]
