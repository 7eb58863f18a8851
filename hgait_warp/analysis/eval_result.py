"""The evaluation result: what ``hgait eval --json`` writes (``eval.json``) and ``hgait report`` reads.

One object per controller; NaN is written as ``null``; ``T`` is the number of steps of a trace and legs
are [FR, FL, RR, RL]. The models check the part the report relies on and keep every other key
(``extra="allow"``): the report reads the result as the plain JSON object it is.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic_core import PydanticCustomError

from hgait_warp.analysis.metrics import commands_at_period_limit

MAX_COMMAND = 100.0  # m/s: far above any command hgait eval runs

Number = Optional[float]  # JSON null is NaN


def _significant(obj: Any, digits: int) -> Any:
    if isinstance(obj, float):
        return float(f"{obj:.{digits}g}") if math.isfinite(obj) else obj
    if isinstance(obj, Mapping):
        return {k: _significant(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_significant(v, digits) for v in obj]
    return obj


def dumps_eval(result: Any, digits: int = 7) -> str:
    """``eval.json``'s text: floats to ``digits`` significant digits (the simulation is float32, whose
    ~7 digits float64's 17 only pad), indented, each list or object of scalars on one line (a 1 000-step
    trace would otherwise take 1 000 lines)."""
    return _dumps(_significant(result, digits), 0) + "\n"


def _dumps(obj: Any, level: int) -> str:
    # json.dumps(indent=1)'s layout, except that a list or object of scalars (a trace, a per-env point) is one line
    if not isinstance(obj, (Mapping, list)):
        return json.dumps(obj)
    children = list(obj.values()) if isinstance(obj, Mapping) else obj
    if not any(isinstance(v, (Mapping, list)) for v in children):
        return json.dumps(obj)
    pad = " " * (level + 1)
    keys = [json.dumps(str(k)) + ": " for k in obj] if isinstance(obj, Mapping) else [""] * len(obj)
    inner = ",\n".join(pad + k + _dumps(v, level + 1) for k, v in zip(keys, children))
    opening, closing = "{}" if isinstance(obj, Mapping) else "[]"
    return f"{opening}\n{inner}\n{' ' * level}{closing}"


class ReportError(ValueError):
    """An eval result or paper file that does not follow the contract; the message says where."""


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class CommandResult(_Open):
    """The measures at one command velocity (``metrics.summarize_by_command``, made JSON by
    ``metrics.summary_to_jsonable``). Besides the two required keys: ``num_envs``,
    ``tracking_error_std`` m/s, ``speed`` m/s, ``power`` W, ``cot``, ``period`` s (null for end-to-end),
    ``fall_rate`` in [0, 1], ``duty_factor`` [4], ``gait`` (name), ``gait_code``, ``footfall_phase`` [4]
    and ``footfall_spread`` [4] in cycles, ``footfall_cycles``, ``stride_period`` s,
    ``expected_footfall_phase`` [4] | null, ``fidelity_error`` [4] | null, ``fidelity_error_max``."""

    command: float = Field(gt=0, le=MAX_COMMAND, strict=True, description="commanded forward velocity, m/s")
    tracking_error: Number = Field(description="mean |v - v_cmd| over the evaluation window, m/s")


class Sweep(_Open):
    """A 0.3 -> 1.5 m/s ramp (``velocity_sweep.sweep_trace``): also ``period`` [T] s (nulls for end-to-end),
    ``gait`` [T] codes, ``gait_names``, ``alive`` [T] and ``tracking_error`` (else computed: mean
    |v - v_cmd| over the alive steps)."""

    time: list[Number] = Field(description="[T] s")
    command: list[Number] = Field(description="[T] m/s")
    velocity: list[Number] = Field(description="[T] measured forward velocity, m/s")

    @model_validator(mode="after")
    def _one_length(self) -> Sweep:
        if not len(self.time) == len(self.command) == len(self.velocity):
            raise ValueError("sweep.time, sweep.command and sweep.velocity differ in length")
        return self


class ContactTrace(_Open):
    """Foot contacts over time (``metrics.contact_trace``), drawn as the appendix's contact diagrams."""

    dt: float = Field(gt=0, description="s between rows")
    contact: list[Any] = Field(description="T x 4 list of 0/1")

    @field_validator("contact")
    @classmethod
    def _four_feet(cls, rows: list[Any]) -> list[Any]:
        if not all(isinstance(r, list) and len(r) == 4 for r in rows):
            raise ValueError("must be a T×4 list of 0/1")
        return rows


class EvalResult(_Open):
    """One controller's evaluation. Results with the same ``controller`` are told apart by
    ``transition``, then ``spec``; results alike in all three but ``seed`` are one controller's seeds
    (summarised as median [min-max]). ``robustness`` is laid out in ``report_robustness``."""

    controller: str = Field(min_length=1, description="names the curves and tables, and picks the paper's row")
    spec: Optional[str] = None
    controller_kind: Optional[Literal["hierarchical", "end_to_end"]] = None
    transition: Optional[str] = Field(None, description="'jump' or 'smooth': pairs multigait results")
    seed: Optional[int] = None
    per_command: list[CommandResult] = Field(min_length=1)
    speed_power: Optional[list[Any]] = Field(None, description="per env {speed, power, cot, command}")
    sweep: Optional[Sweep] = None
    contacts: Optional[dict[str, ContactTrace]] = Field(None, description="{label: contact trace}")
    gaits: Optional[dict[str, Any]] = Field(None, description="the spec's gaits in code order, {name: [4 phases]}")
    provenance: Optional[dict[str, Any]] = None
    evaluation: Optional[dict[str, Any]] = Field(None, description="how the eval ran (device, envs, seconds)")
    robustness: Optional[dict[str, Any]] = None


def _field_error(loc: tuple, message: str, value: Any) -> ValidationError:
    """A validation error at ``loc`` inside the model being checked (pydantic prefixes the outer fields), so
    that a cross-field check names the exact entry, as pydantic's own errors do."""
    error = PydanticCustomError("paper", message)
    return ValidationError.from_exception_data("Paper", [{"type": error, "loc": loc, "input": value}])


Watts = Optional[Annotated[float, Field(ge=0)]]  # null: no data in that bin


class PaperEnergy(BaseModel):
    """The paper's logged energy per bin of measured speed, bins [c − w/2, c + w/2) as in
    ``metrics.energy_by_speed_bins``: mean mechanical power Σ|τ·q̇| (W) per controller and bin, the COT
    where the paper's data gives it (P/(m·g·v) with its ``mass`` and the bin's mean speed) and the sample
    count where it is given. Every row has one value per bin; null where there is none."""

    model_config = ConfigDict(extra="allow")

    bin_width: float = Field(gt=0, description="m/s")
    bin_centers: list[float] = Field(min_length=1, description="m/s, increasing, bins not overlapping")
    mass: Optional[float] = Field(None, gt=0, description="kg: the robot mass the paper's COT divides by")
    power: dict[str, list[Watts]] = Field(min_length=1, description="{controller: W per bin}")
    cot: dict[str, list[Watts]] = Field(default_factory=dict, description="{controller: COT per bin}")
    samples: dict[str, list[Optional[Annotated[int, Field(ge=1)]]]] = Field(
        default_factory=dict, description="{controller: logged samples per bin}"
    )

    @model_validator(mode="after")
    def _one_value_per_bin(self) -> PaperEnergy:
        centers = self.bin_centers
        for i in range(1, len(centers)):
            if centers[i] - centers[i - 1] < self.bin_width - 1e-9:
                raise _field_error(
                    ("bin_centers", i),
                    f"bins of width {self.bin_width:g} must increase without overlapping",
                    centers[i],
                )
        for table in ("power", "cot", "samples"):
            for name, values in getattr(self, table).items():
                if len(values) != len(centers):
                    raise _field_error(
                        (table, name), f"must have one value per bin ({len(centers)}), got {len(values)}", values
                    )
                if table == "power":
                    continue
                if name not in self.power:
                    raise _field_error((table, name), "has no power row", values)
                for i, (v, p) in enumerate(zip(values, self.power[name])):
                    if v is not None and p is None:
                        raise _field_error((table, name, i), "given for a bin without power", v)
        return self


class Paper(BaseModel):
    """The paper's numbers (package data ``paper.json``): tracking error per controller and command, and
    optionally its logged energy per bin of measured speed (``PaperEnergy``)."""

    model_config = ConfigDict(extra="allow")

    commands: list[float]
    tracking_error: dict[str, list[Number]]
    energy: Optional[PaperEnergy] = None

    @model_validator(mode="after")
    def _one_value_per_command(self) -> Paper:
        for name, values in self.tracking_error.items():
            if len(values) != len(self.commands):
                raise ValueError(f"tracking_error[{name!r}] must have one value per command")
        return self


def _path(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _problem(exc: ValidationError) -> str:
    err = exc.errors(include_url=False)[0]
    loc = _path(tuple(err["loc"]))
    message = err["msg"].removeprefix("Value error, ")
    return f"{loc}: {message}" if loc else message


def validate_eval(ev: Any, where: str = "eval result") -> dict[str, Any]:
    """``ev`` checked against ``EvalResult`` and returned as the plain object; ReportError naming the
    field otherwise."""
    if not isinstance(ev, dict):
        raise ReportError(f"{where}: expected a JSON object, got {type(ev).__name__}")
    try:
        EvalResult.model_validate(ev)
    except ValidationError as exc:
        raise ReportError(f"{where}: {_problem(exc)}") from None
    return dict(ev)


def check_paper(paper: Any, where: str = "paper") -> None:
    if not isinstance(paper, dict):
        raise ReportError(f"{where}: expected a JSON object")
    try:
        Paper.model_validate(paper)
    except ValidationError as exc:
        raise ReportError(f"{where}: {_problem(exc)}") from None


def number(x: Any) -> float:
    """A JSON number (or null) as a float; NaN for null or anything non-numeric."""
    if isinstance(x, bool) or x is None:
        return math.nan
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def command_key(x: Any) -> float:
    """A command velocity as the key that per-command tables share (rounded, so 0.3 from JSON meets 0.3)."""
    return round(float(x), 6)


def numbers(x: Any) -> np.ndarray:
    """A JSON list of numbers/nulls as a float array (null -> NaN)."""
    if x is None:
        return np.zeros(0)
    try:
        return np.array([np.nan if v is None else v for v in x], dtype=float)
    except (TypeError, ValueError):
        return np.zeros(0)


def rows_by_command(ev: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return sorted(ev["per_command"], key=lambda r: number(r["command"]))


def commands_with_period_parked(ev: Mapping[str, Any]) -> list[float] | None:
    """The commands at which the high level parks the CPG period at an end of its range
    (``metrics.commands_at_period_limit``); None where the eval cannot tell: an end-to-end controller, a period held
    by ``--period``, or an eval from before ``evaluation.cpg_period_range`` was recorded."""
    evaluation = ev.get("evaluation") or {}
    limits = evaluation.get("cpg_period_range")
    if limits is None or evaluation.get("fixed_period") is not None:
        return None
    return commands_at_period_limit(rows_by_command(ev), limits)


def column(ev: Mapping[str, Any], key: str) -> np.ndarray:
    return np.array([number(r.get(key)) for r in rows_by_command(ev)])


def controller_labels(evals: Sequence[Mapping[str, Any]]) -> list[str]:
    """A unique label per eval: its controller name, then ' (transition)', then ' [spec]', then
    ' #k' where names still collide."""
    labels = [str(e["controller"]) for e in evals]
    for extra in (
        lambda e: f" ({e.get('transition')})" if e.get("transition") else "",
        lambda e: f" [{e.get('spec')}]" if e.get("spec") else "",
    ):
        counts = {lbl: labels.count(lbl) for lbl in labels}
        labels = [lbl + extra(e) if counts[lbl] > 1 else lbl for lbl, e in zip(labels, evals)]
    seen: dict[str, int] = {}
    out = []
    for lbl in labels:
        if labels.count(lbl) > 1:
            seen[lbl] = seen.get(lbl, 0) + 1
            lbl = f"{lbl} #{seen[lbl]}"
        out.append(lbl)
    return out


def paper_key(
    ev: Mapping[str, Any],
    paper: Mapping[str, Any] | None,
    measure: Literal["tracking_error", "energy"] = "tracking_error",
) -> str | None:
    """The paper's row for this eval in one of its tables (``tracking_error``, or ``energy``: the power
    table): its controller name, else its spec name, else None."""
    if not paper:
        return None
    table = (paper.get("energy") or {}).get("power", {}) if measure == "energy" else paper.get(measure, {})
    for key in (ev.get("controller"), ev.get("spec")):
        if isinstance(key, str) and key in table:
            return key
    return None


def paper_tracking(paper: Mapping[str, Any] | None, key: str | None) -> dict[float, float]:
    """{command: paper's tracking error} for one paper row (empty without one)."""
    if not paper or key is None:
        return {}
    return {command_key(c): number(v) for c, v in zip(paper["commands"], paper["tracking_error"][key])}


def paper_energy(paper: Mapping[str, Any] | None, key: str | None) -> dict[str, Any] | None:
    """One paper row's energy by speed bin (``paper_key(ev, paper, "energy")``): arrays keyed ``center``
    (m/s), ``power`` (W), ``cot`` and ``samples`` (NaN where not given), and the ``width`` of a bin; None
    without one."""
    energy = (paper or {}).get("energy")
    if not energy or key is None or key not in energy["power"]:
        return None
    n = len(energy["bin_centers"])
    return {
        "center": numbers(energy["bin_centers"]),
        "width": number(energy["bin_width"]),
        **{table: numbers(energy.get(table, {}).get(key, [None] * n)) for table in ("power", "cot", "samples")},
    }


def fmt(x: Any, digits: int = 3) -> str:
    v = number(x)
    return "—" if math.isnan(v) else f"{v:.{digits}f}"
