"""Evaluation under conditions a controller was not trained for, and the robustness curves.

An eval condition is a ``Randomization`` laid over the controller's spec in place of its training
randomisation: ``hgait eval`` runs the nominal robot (no randomisation, no noise) unless a condition
is given, so a robust controller and a paper one are measured alike. ``conditions(...)`` builds one
from the CLI's ``--friction``, ``--mass-scale``, ``--push``, ``--latency``; ``curves(...)`` sweeps
each axis alone at fixed commands and records tracking error and fall rate per value.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
from pydantic import ValidationError

from gaitspec import GaitSpec
from gaitspec.models import error_summary
from gaitspec.randomization import Randomization

# The robustness axes: one condition per value, the others nominal (robot.friction 0.8, mass x1, ...).
AXES: dict[str, tuple[float, ...]] = {
    "friction": (0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2),
    "trunk_mass_scale": (0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4),
    "push": (0.0, 0.25, 0.5, 0.75, 1.0),  # kick speed, m/s, every PUSH_INTERVAL s
    "latency": (0, 1, 2, 4, 8),  # physics steps
}
AXIS_UNITS = {
    "friction": "floor friction coefficient",
    "trunk_mass_scale": "trunk mass ×",
    "push": "push kick (m/s)",
    "latency": "action latency (physics steps)",
}
PUSH_INTERVAL = 3.0  # s between kicks
MAX_WORLDS = 8192  # worlds per rollout of the curves: conditions side by side up to this many


def conditions(
    base: Mapping | None = None,
    *,
    friction: float | None = None,
    mass_scale: float | None = None,
    push: float | None = None,
    push_interval: float = PUSH_INTERVAL,
    latency: int | None = None,
) -> Randomization:
    """An eval condition: ``base`` (a ``randomization:`` mapping, e.g. ranges) with each given value
    held fixed. Raises pydantic's ValidationError (with field paths) for a value out of bounds."""
    data = dict(base or {})
    if friction is not None:
        data["friction"] = (friction, friction)
    if mass_scale is not None:
        data["trunk_mass_scale"] = (mass_scale, mass_scale)
    if push is not None:
        data["pushes"] = {"interval": push_interval, "velocity": (push, push)} if push > 0 else None
    if latency is not None:
        data["latency"] = (latency, latency)
    return Randomization.model_validate(data)


def under(spec: GaitSpec, condition: Randomization | None) -> GaitSpec:
    """``spec`` with its randomisation replaced by ``condition`` (None: the nominal robot), validated
    as a whole (a push interval must still fit the spec's control step)."""
    data = spec.model_dump()
    data["randomization"] = (condition or Randomization()).model_dump()
    try:
        return GaitSpec.model_validate(data)
    except ValidationError as exc:
        raise ValueError(error_summary(exc)) from None


def axis_condition(axis: str, value: float) -> Randomization:
    if axis == "friction":
        return conditions(friction=value)
    if axis == "trunk_mass_scale":
        return conditions(mass_scale=value)
    if axis == "push":
        return conditions(push=value)
    if axis == "latency":
        return conditions(latency=int(value))
    raise ValueError(f"unknown robustness axis {axis!r} (known: {', '.join(AXES)})")


def summarize(per_command: Sequence[Mapping]) -> dict:
    """One condition's numbers: the mean tracking error and fall rate over the commands, and per command."""
    err = [r.get("tracking_error") for r in per_command]
    falls = [r.get("fall_rate") for r in per_command]
    finite = [e for e in err if e is not None and np.isfinite(e)]
    return {
        "tracking_error": float(np.mean(finite)) if finite else None,
        "fall_rate": float(np.mean([f for f in falls if f is not None])) if any(f is not None for f in falls) else None,
        "per_command": [
            {"command": r["command"], "tracking_error": r.get("tracking_error"), "fall_rate": r.get("fall_rate")}
            for r in per_command
        ],
    }


def covering(conds: Sequence[Randomization]) -> Randomization:
    """One randomisation whose ranges hold every condition of ``conds`` (friction, trunk mass, latency,
    kick speed at ``PUSH_INTERVAL``): the spec of a rollout that runs them all side by side, each world
    held to its own (``DomainRandomization.hold_per_world``)."""

    def span(values: Sequence[tuple[float, float] | None]) -> tuple[float, float] | None:
        held = [v for v in values if v is not None]
        return (min(v[0] for v in held), max(v[1] for v in held)) if held else None

    kicks = span([c.pushes.velocity if c.pushes else None for c in conds])
    return Randomization.model_validate(
        {
            "friction": span([c.friction for c in conds]),
            "trunk_mass_scale": span([c.trunk_mass_scale for c in conds]),
            "latency": (0, max(c.latency[1] for c in conds)),
            "pushes": {"interval": PUSH_INTERVAL, "velocity": (0.0, kicks[1])} if kicks else None,
        }
    )


def curves(
    spec: GaitSpec,
    measure: Callable[[GaitSpec, list[Randomization]], list[list[dict]]],
    axes: Mapping[str, Sequence[float]] | None = None,
    on_condition: Callable[[str, float, dict], None] | None = None,
) -> dict:
    """``{axis: [{value, tracking_error, fall_rate, per_command}, ...]}`` for every value of every axis
    (default ``AXES``): ``measure(spec under covering(conditions), conditions)`` runs them all at once and
    gives each condition's per-command summaries, in order."""
    axes = AXES if axes is None else axes
    grid = [(axis, value) for axis, values in axes.items() for value in values]
    conds = [axis_condition(axis, value) for axis, value in grid]
    measured = measure(under(spec, covering(conds)), conds)
    out: dict[str, list[dict]] = {axis: [] for axis in axes}
    for (axis, value), per_command in zip(grid, measured):
        row = {"value": value, **summarize(per_command)}
        out[axis].append(row)
        if on_condition is not None:
            on_condition(axis, value, row)
    return {"push_interval": PUSH_INTERVAL, "axes": out}
