"""``hgait report``: the paper's figures (PNG) and a Markdown summary from eval results.

Matplotlib only (the Agg canvas, no pyplot state); no Warp, MuJoCo or torch.

The eval-result contract
========================
An **eval result** is one JSON object (``eval.json``, what ``hgait eval --json`` writes) per
controller. NaN is written as ``null``. Keys (``T`` = steps of a trace, legs [FR, FL, RR, RL]):

``controller`` (str, required)
    The controller's name, e.g. ``"trot"``, ``"multigait"``, ``"baseline"``. Names the curves and
    tables, and picks the paper's numbers (``results/paper.json`` ``tracking_error[controller]``,
    else ``[spec]``). Results with the same name are told apart by transition, then spec.
``spec`` (str), ``controller_kind`` (``"hierarchical"`` / ``"end_to_end"``), ``transition``
    (``"jump"`` / ``"smooth"``), ``seed`` (int, optional)
    Shown in the tables; ``transition`` pairs multigait results for the smooth-vs-jump rows; results
    alike in all three but ``seed`` are one controller's seeds, summarised as median [min–max].
``per_command`` (list, required, non-empty)
    One object per command velocity: ``summary_to_jsonable(summarize_by_command(traj, ...))``
    from :mod:`hgait_warp.analysis.metrics`. Keys (all but ``command`` and ``tracking_error`` optional):
    ``command`` m/s, ``num_envs``, ``tracking_error`` / ``tracking_error_std`` m/s, ``speed``
    m/s, ``power`` W, ``cot``, ``period`` s (null for end-to-end), ``fall_rate`` ∈ [0, 1],
    ``duty_factor`` [4], ``gait`` (name), ``gait_code``, ``footfall_phase`` [4] and
    ``footfall_spread`` [4] in cycles, ``footfall_cycles``, ``stride_period`` s,
    ``expected_footfall_phase`` [4] | null, ``fidelity_error`` [4] | null,
    ``fidelity_error_max`` cycles | null.
``speed_power`` (list, optional)
    Per env points ``{speed m/s, power W, cot, command}`` (``metrics.speed_power_pairs``), binned
    by measured speed for the energy figure.
``sweep`` (object, optional)
    A 0.3 → 1.5 m/s ramp: ``time`` [T] s, ``command`` [T] m/s, ``velocity`` [T] m/s,
    ``period`` [T] s (nulls for end-to-end), ``gait`` [T] int codes; optional ``gait_names``
    [names by code], ``alive`` [T] bool, ``tracking_error`` (else computed: mean |v − v_cmd|
    over the alive steps). ``metrics.sweep_trace`` builds it.
``contacts`` (object, optional)
    ``{label: {dt: s, contact: T×4 list of 0/1}}`` — e.g. one per gait or command
    (``metrics.contact_trace``); drawn as the appendix's contact diagrams.
``gaits`` (object, optional)
    The spec's gaits in code order, ``{name: [4 phases, rad]}``: names the sweep's gait codes.
``provenance`` (object, optional)
    Anything worth listing (spec hash, commit, device, wall time, env steps); shown verbatim.
``evaluation`` (object, optional)
    How the eval ran (device, commit, envs per command, seconds, warm-up, sweep seconds).
``robustness`` (object, optional)
    Tracking error and fall rate per condition of friction, trunk mass, pushes and latency
    (``hgait eval --robustness``; the layout is in :mod:`hgait_warp.analysis.report_robustness`).

``paper`` is ``results/paper.json``: ``{commands: [m/s], tracking_error: {controller: [m/s]}}``.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from importlib import resources
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from hgait_warp.analysis.metrics import (
    ENERGY_BIN_CENTERS,
    ENERGY_BIN_WIDTH,
    FIDELITY_TARGET,
    LEGS,
    energy_by_speed_bins,
    footfall_phases,
    sweep_tracking_error,
)
from hgait_warp.analysis.report_robustness import plot_robustness, robustness_markdown
from hgait_warp.analysis.seeds import seeds_markdown

PAPER_DATA = "paper.json"  # package data of hgait_warp.analysis (results/paper.json is the same file)
MAX_CONTACT_SECONDS = 3.0
_COLORS = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#7f7f7f", "#bcbd22",
]  # fmt: skip
_GAIT_COLORS = ["#a6cee3", "#fdbf6f", "#b2df8a", "#cab2d6", "#fb9a99", "#ffff99"]


class ReportError(ValueError):
    """An eval result or paper file that does not follow the contract; the message says where."""


# --------------------------------------------------------------------------------------------
# loading and checking


def _num(x: Any) -> float:
    """A JSON number (or null) as a float; NaN for null or anything non-numeric."""
    if isinstance(x, bool) or x is None:
        return math.nan
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _arr(x: Any) -> np.ndarray:
    """A JSON list of numbers/nulls as a float array (null → NaN)."""
    if x is None:
        return np.zeros(0)
    try:
        return np.array([np.nan if v is None else v for v in x], dtype=float)
    except (TypeError, ValueError):
        return np.zeros(0)


MAX_COMMAND = 100.0  # m/s: far above any command hgait eval runs


def validate_eval(ev: Any, where: str = "eval result") -> dict[str, Any]:
    """Check the required part of the contract; raise :class:`ReportError` naming the problem."""
    if not isinstance(ev, Mapping):
        raise ReportError(f"{where}: expected a JSON object, got {type(ev).__name__}")
    name = ev.get("controller")
    if not isinstance(name, str) or not name:
        raise ReportError(f"{where}: 'controller' must be a non-empty string")
    rows = ev.get("per_command")
    if not isinstance(rows, list) or not rows:
        raise ReportError(f"{where}: 'per_command' must be a non-empty list")
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping):
            raise ReportError(f"{where}: per_command[{i}] is not an object")
        for key in ("command", "tracking_error"):
            if key not in row:
                raise ReportError(f"{where}: per_command[{i}] has no '{key}'")
        if not 0 < _num(row["command"]) <= MAX_COMMAND:  # NaN fails too
            raise ReportError(f"{where}: per_command[{i}].command must be a velocity in (0, {MAX_COMMAND:g}] m/s, "
                              f"got {row['command']!r}")  # fmt: skip
    for key in ("speed_power", "contacts", "sweep"):
        v = ev.get(key)
        if v is None:
            continue
        if key == "speed_power" and not isinstance(v, list):
            raise ReportError(f"{where}: 'speed_power' must be a list")
        if key in ("contacts", "sweep") and not isinstance(v, Mapping):
            raise ReportError(f"{where}: '{key}' must be an object")
    sweep = ev.get("sweep")
    if sweep:
        for key in ("time", "command", "velocity"):
            if not isinstance(sweep.get(key), list):
                raise ReportError(f"{where}: sweep.{key} must be a list")
        if not len(sweep["time"]) == len(sweep["command"]) == len(sweep["velocity"]):
            raise ReportError(f"{where}: sweep.time, sweep.command and sweep.velocity differ in length")
    for label, entry in (ev.get("contacts") or {}).items():
        c = entry.get("contact") if isinstance(entry, Mapping) else None
        if not isinstance(c, list) or not all(isinstance(r, list) and len(r) == 4 for r in c):
            raise ReportError(f"{where}: contacts[{label!r}].contact must be a T×4 list of 0/1")
        if math.isnan(_num(entry.get("dt"))) or _num(entry.get("dt")) <= 0:
            raise ReportError(f"{where}: contacts[{label!r}].dt must be a positive number")
    return dict(ev)


def load_eval_file(path: Path) -> list[dict[str, Any]]:
    """Eval results from one JSON file (an object, or a list of objects) or a folder holding
    ``eval.json`` (else every ``**/eval.json`` under it). Raises ReportError for anything missing
    or invalid."""
    path = Path(path)
    if path.is_dir():
        files = [path / "eval.json"] if (path / "eval.json").is_file() else sorted(path.glob("**/eval.json"))
        if not files:
            raise ReportError(f"{path}: no eval.json in this folder")
    elif path.is_file():
        files = [path]
    else:
        raise ReportError(f"{path}: no such file or folder")
    out = []
    for f in files:
        try:
            data = json.loads(f.read_text())
        except (OSError, UnicodeDecodeError) as exc:
            raise ReportError(f"{f}: cannot read: {exc}") from None
        except json.JSONDecodeError as exc:
            raise ReportError(f"{f}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
        items = data if isinstance(data, list) else [data]
        for i, item in enumerate(items):
            out.append(validate_eval(item, f"{f}" + (f"[{i}]" if isinstance(data, list) else "")))
    return out


def load_paper(path: Path | None = None) -> dict[str, Any]:
    """The paper's numbers shipped with the package (or the file ``path``), checked; raises ReportError."""
    if path is None:
        where = f"hgait_warp/analysis/{PAPER_DATA}"
        text = resources.files("hgait_warp.analysis").joinpath(PAPER_DATA).read_text(encoding="utf-8")
    else:
        where = str(path)
        try:
            text = Path(path).read_text()
        except FileNotFoundError:
            raise ReportError(f"{path}: no such file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ReportError(f"{path}: cannot read: {exc}") from None
    try:
        paper = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ReportError(f"{where}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    check_paper(paper, where)
    return paper


def check_paper(paper: Any, where: str = "paper") -> None:
    if not isinstance(paper, Mapping):
        raise ReportError(f"{where}: expected a JSON object")
    commands = paper.get("commands")
    table = paper.get("tracking_error")
    if not isinstance(commands, list) or not isinstance(table, Mapping):
        raise ReportError(f"{where}: needs 'commands' (list) and 'tracking_error' ({{controller: list}})")
    for name, values in table.items():
        if not isinstance(values, list) or len(values) != len(commands):
            raise ReportError(f"{where}: tracking_error[{name!r}] must have one value per command")


# --------------------------------------------------------------------------------------------
# labels, colours, paper numbers


def controller_labels(evals: Sequence[Mapping[str, Any]]) -> list[str]:
    """A unique label per eval: its controller name, then ' (transition)', then ' [spec]', then
    ' #k' where names still collide."""
    labels = [str(e["controller"]) for e in evals]
    for extra in (lambda e: f" ({e.get('transition')})" if e.get("transition") else "",
                  lambda e: f" [{e.get('spec')}]" if e.get("spec") else ""):  # fmt: skip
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


def paper_key(ev: Mapping[str, Any], paper: Mapping[str, Any] | None) -> str | None:
    """The paper's row for this eval: its controller name, else its spec name, else None."""
    if not paper:
        return None
    table = paper.get("tracking_error", {})
    for key in (ev.get("controller"), ev.get("spec")):
        if isinstance(key, str) and key in table:
            return key
    return None


def paper_tracking(paper: Mapping[str, Any] | None, key: str | None) -> dict[float, float]:
    """{command: paper's tracking error} for one paper row (empty without one)."""
    if not paper or key is None:
        return {}
    return {round(float(c), 6): _num(v) for c, v in zip(paper["commands"], paper["tracking_error"][key])}


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "controller"


def _rows(ev: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return sorted(ev["per_command"], key=lambda r: _num(r["command"]))


def _column(ev: Mapping[str, Any], key: str) -> np.ndarray:
    return np.array([_num(r.get(key)) for r in _rows(ev)])


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


# --------------------------------------------------------------------------------------------
# figures


def plot_tracking_error(evals, labels, colors, paper, path: Path) -> Path:
    """Tracking error vs command velocity: ours solid (± std over envs), the paper's dashed. The legend
    names each controller once (its colour) and the two line styles once, beside the axes."""
    from matplotlib.lines import Line2D

    fig = Figure(figsize=(8.6, 4.8))
    ax = fig.add_subplot()
    drawn_paper: set[str] = set()
    handles = []
    for ev, label, color in zip(evals, labels, colors):
        x, y, s = _column(ev, "command"), _column(ev, "tracking_error"), _column(ev, "tracking_error_std")
        ax.errorbar(x, y, yerr=np.where(np.isnan(s), 0.0, s), color=color, marker="o", capsize=3, lw=1.8)
        handles.append(Line2D([], [], color=color, lw=6, label=label))
        key = paper_key(ev, paper)
        if key is not None and key not in drawn_paper:
            drawn_paper.add(key)
            pt = paper_tracking(paper, key)
            px = sorted(pt)
            ax.plot(px, [pt[c] for c in px], color=color, ls="--", marker="x", lw=1.2, alpha=0.8)
    handles.append(Line2D([], [], color="gray", marker="o", lw=1.8, label="ours (± std over envs)"))
    if drawn_paper:
        handles.append(Line2D([], [], color="gray", ls="--", marker="x", lw=1.2, label="paper"))
    ax.set_xlabel("command velocity (m/s)")
    ax.set_ylabel("tracking error mean |v − v_cmd| (m/s)")
    ax.set_title("Velocity tracking error by command")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
              frameon=False)  # fmt: skip
    return _save(fig, path)


def plot_energy(evals, labels, colors, path: Path) -> Path | None:
    """Mean power and COT vs measured speed, in the paper's 0.2 m/s bins (0.1 … 1.5 m/s)."""
    series = []
    for ev, label, color in zip(evals, labels, colors):
        pts = [p for p in (ev.get("speed_power") or []) if isinstance(p, Mapping)]
        if not pts:
            continue
        speeds = [_num(p.get("speed")) for p in pts]
        powers = [_num(p.get("power")) for p in pts]
        cots = [_num(p.get("cot")) for p in pts]
        bins = energy_by_speed_bins(speeds, powers, ENERGY_BIN_CENTERS, ENERGY_BIN_WIDTH, cots=cots)
        series.append((label, color, bins))
    if not series:
        return None
    fig = Figure(figsize=(11, 4.4))
    ax_p, ax_c = fig.subplots(1, 2)
    for label, color, b in series:
        ax_p.plot(b["center"], b["power"], color=color, marker="o", lw=1.8, label=label)
        ax_c.plot(b["center"], b["cot"], color=color, marker="o", lw=1.8, label=label)
    for ax, ylabel, title in (
        (ax_p, "mean mechanical power Σ|τ·q̇| (W)", "Mechanical power"),
        (ax_c, "cost of transport P/(m·g·v) (–)", "Cost of transport"),
    ):
        ax.set_xlabel(f"measured speed, {ENERGY_BIN_WIDTH:g} m/s bins (bin centre, m/s)")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.set_xticks(ENERGY_BIN_CENTERS)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Energy by measured speed ({ENERGY_BIN_WIDTH:g} m/s bins)")
    fig.text(0.5, -0.02, "Empty bins are left out (no env ran at that speed); the paper gives these only as a figure.",
             ha="center", va="top", fontsize=8, style="italic", color="0.35")  # fmt: skip
    return _save(fig, path)


def plot_cpg_period(evals, labels, colors, path: Path) -> Path | None:
    """The CPG period the high level chose vs command (solid line, dots), and the measured stride
    (open rings on top: a ring around a dot is a stride that kept the CPG's period)."""
    fig = Figure(figsize=(7.5, 4.8))
    ax = fig.add_subplot()
    any_line = any_stride = False
    for ev, label, color in zip(evals, labels, colors):
        x, period, stride = _column(ev, "command"), _column(ev, "period"), _column(ev, "stride_period")
        if np.isfinite(period).any():
            ax.plot(x, period, color=color, marker="o", ms=5, lw=1.8, label=label, zorder=2)
            any_line = True
            if np.isfinite(stride).any():
                ax.plot(x, stride, ls="none", marker="o", ms=11, mfc="none", mec=color, mew=1.5, zorder=3)
                any_stride = True
    if not any_line:
        return None
    if any_stride:
        ax.plot([], [], ls="none", marker="o", ms=11, mfc="none", mec="gray", mew=1.5,
                label="rings: measured stride (FR touchdowns)")  # fmt: skip
    ax.set_xlabel("command velocity (m/s)")
    ax.set_ylabel("period (s)")
    ax.set_title("CPG period chosen by the high level vs command")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _spans(codes: np.ndarray) -> list[tuple[int, int, int]]:
    """(start, end, code) runs of equal codes."""
    if codes.size == 0:
        return []
    cut = np.flatnonzero(codes[1:] != codes[:-1]) + 1
    starts = np.concatenate(([0], cut))
    ends = np.append(cut, codes.size)
    return [(int(s), int(e), int(codes[s])) for s, e in zip(starts, ends)]


def _gait_names(ev: Mapping[str, Any], sweep: Mapping[str, Any]) -> list[str]:
    if isinstance(sweep.get("gait_names"), list):
        return [str(n) for n in sweep["gait_names"]]
    if isinstance(ev.get("gaits"), Mapping):
        return [str(n) for n in ev["gaits"]]
    return []


def sweep_error(ev: Mapping[str, Any]) -> float:
    """Tracking error through the eval's sweep (its own value, else computed from the trace)."""
    sweep = ev.get("sweep") or {}
    if not sweep:
        return math.nan
    if sweep.get("tracking_error") is not None:
        return _num(sweep["tracking_error"])
    alive = sweep.get("alive")
    cmd, vel = _arr(sweep["command"]), _arr(sweep["velocity"])
    mask = np.isfinite(vel) & (np.asarray(alive, bool) if isinstance(alive, list) and len(alive) == len(vel) else True)
    return sweep_tracking_error(cmd[mask], vel[mask])


def plot_sweeps(evals, labels, colors, path: Path) -> Path | None:
    """Per controller: command and measured velocity vs time through the sweep, gait shaded
    (left); the CPG period (right), as the paper's Fig. 5 / appendix."""
    items = [(ev, lbl, c) for ev, lbl, c in zip(evals, labels, colors) if ev.get("sweep")]
    if not items:
        return None
    fig = Figure(figsize=(12, 3.2 * len(items)))
    axes = fig.subplots(len(items), 2, squeeze=False)
    for (ev, label, color), (ax_v, ax_p) in zip(items, axes):
        sw = ev["sweep"]
        t, cmd, vel = _arr(sw["time"]), _arr(sw["command"]), _arr(sw["velocity"])
        codes = _arr(sw.get("gait"))
        names = _gait_names(ev, sw)
        handles = []
        shade = ev.get("controller_kind") != "end_to_end"
        if shade and codes.size == t.size and t.size and np.isfinite(codes).all() and (codes >= 0).any():
            seen = set()
            dt = float(t[1] - t[0]) if t.size > 1 else 0.0
            for s, e, code in _spans(codes.astype(int)):
                if code < 0:
                    continue
                gcolor = _GAIT_COLORS[code % len(_GAIT_COLORS)]
                ax_v.axvspan(t[s], t[e - 1] + dt, color=gcolor, alpha=0.35, lw=0)
                if code not in seen:
                    seen.add(code)
                    name = names[code] if code < len(names) else f"gait {code}"
                    handles.append(Patch(color=gcolor, alpha=0.5, label=name))
        (lc,) = ax_v.plot(t, cmd, color="k", ls="--", lw=1.4, label="command")
        (lv,) = ax_v.plot(t, vel, color=color, lw=1.4, label="measured")
        ax_v.set_xlabel("time (s)")
        ax_v.set_ylabel("forward velocity (m/s)")
        ax_v.set_title(f"{label}: velocity tracking through the sweep (mean |v − v_cmd| = {_fmt(sweep_error(ev))} m/s)")
        ax_v.grid(alpha=0.3)
        ax_v.legend(handles=[lc, lv, *handles], fontsize=8, loc="upper left")
        period = _arr(sw.get("period"))
        if period.size == t.size and np.isfinite(period).any():
            ax_p.plot(t, period, color=color, lw=1.4)
            ax_p.set_ylim(bottom=0)
            ax_p.set_title(f"{label}: CPG period")
        else:
            ax_p.text(0.5, 0.5, "no CPG (end-to-end controller)", ha="center", va="center", transform=ax_p.transAxes)
            ax_p.set_title(f"{label}: CPG period")
        ax_p.set_xlabel("time (s)")
        ax_p.set_ylabel("CPG period (s)")
        ax_p.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_contacts(ev: Mapping[str, Any], label: str, path: Path, max_seconds: float = MAX_CONTACT_SECONDS) -> Path | None:
    """The appendix's contact plot: a horizontal bar per leg (FR, FL, RR, RL from the top) where
    the foot is on the ground, one panel per trace (gait or command)."""
    contacts = ev.get("contacts") or {}
    if not contacts:
        return None
    fig = Figure(figsize=(10, 1.9 * len(contacts) + 0.6))
    axes = fig.subplots(len(contacts), 1, squeeze=False)[:, 0]
    for ax, (name, entry) in zip(axes, contacts.items()):
        dt = _num(entry["dt"])
        c = np.asarray(entry["contact"], dtype=bool).reshape(-1, 4)
        c = c[: max(int(round(max_seconds / dt)), 1)]
        for row, leg in enumerate(LEGS):
            col = c[:, row]
            runs = [(s * dt, (e - s) * dt) for s, e, v in _spans(col.astype(int)) if v == 1]
            ax.broken_barh(runs, (len(LEGS) - 1 - row - 0.35, 0.7), facecolor="#333333")
        ax.set_yticks(range(len(LEGS)))
        ax.set_yticklabels(LEGS[::-1])
        ax.set_ylim(-0.6, len(LEGS) - 0.4)
        ax.set_xlim(0, max(c.shape[0] * dt, dt))
        ax.set_xlabel("time (s)")
        ax.set_ylabel("leg")
        foot = footfall_phases(c, dt, debounce_steps=2)
        pattern = " ".join(f"{leg} {_fmt(p, 2)}" for leg, p in zip(LEGS[1:], foot.phase[1:]))
        ax.set_title(f"{name}: touchdown phase vs FR (cycles): {pattern}; stride {_fmt(foot.stride_period, 2)} s", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(f"{label}: foot contacts (black = stance)")
    fig.tight_layout()
    return _save(fig, path)


# --------------------------------------------------------------------------------------------
# Markdown


def _fmt(x: Any, digits: int = 3) -> str:
    v = _num(x)
    return "—" if math.isnan(v) else f"{v:.{digits}f}"


def _fmt_vec(v: Any, digits: int = 2) -> str:
    a = _arr(v) if isinstance(v, list) else np.zeros(0)
    return "—" if a.size == 0 or np.isnan(a).all() else " / ".join(_fmt(x, digits) for x in a)


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def summary_markdown(evals, labels, paper, figures: Sequence[Path]) -> str:
    lines = ["# hgait evaluation report", ""]
    lines.append(
        "Ours: mean over envs of each env's mean |v − v_cmd| after warm-up (± std over envs). "
        "Paper: `results/paper.json` (the authors' public code, `shared/reference/original-implementation.md`; "
        "their multigait used the `jump` transition). Power is Σ|τ·q̇| in W, COT = P/(m·g·v) with the measured "
        f"speed; fidelity error is the largest circular distance (cycles) between a leg's measured touchdown "
        f"phase relative to FR and the spec's; target ≤ {FIDELITY_TARGET:g}."
    )
    lines.append("")
    if figures:
        lines.append("Figures: " + ", ".join(f"[{p.name}]({p.name})" for p in figures))
        lines.append("")

    lines += ["## Controllers", ""]
    rows = []
    for ev, label in zip(evals, labels):
        listed = [", ".join(f"{k}: {v}" for k, v in block.items()) if isinstance(block, Mapping) else "—"
                  for block in (ev.get("provenance"), ev.get("evaluation"))]  # fmt: skip
        meta = [str(ev.get(k, "—")) for k in ("spec", "controller_kind", "transition")]
        rows.append([label, *meta, *listed])
    lines += _md_table(["controller", "spec", "kind", "transition", "provenance (training)", "evaluation"], rows)
    lines.append("")

    # our tracking error against the paper's, one column pair per controller
    commands = sorted({round(_num(r["command"]), 6) for ev in evals for r in ev["per_command"]})
    header = ["command (m/s)"]
    columns: list[tuple[str, Any]] = []  # ("ours", eval) or ("paper", key); the paper's once per row
    shown: set[str] = set()
    for ev, label in zip(evals, labels):
        header.append(f"{label} ours")
        columns.append(("ours", ev))
        key = paper_key(ev, paper)
        if key is not None and key not in shown:
            shown.add(key)
            header.append(f"paper {key}")
            columns.append(("paper", key))
    rows = []
    for c in commands:
        row = [f"{c:g}"]
        for kind, item in columns:
            if kind == "ours":
                ours = {round(_num(r["command"]), 6): r for r in item["per_command"]}
                row.append(_fmt(ours[c]["tracking_error"]) if c in ours else "—")
            else:
                row.append(_fmt(paper_tracking(paper, item).get(c)))
        rows.append(row)
    lines += ["## Tracking error (m/s): ours vs the paper", ""]
    lines += _md_table(header, rows)
    lines.append("")
    lines += seeds_markdown(evals, [paper_tracking(paper, paper_key(ev, paper)) for ev in evals])

    for ev, label in zip(evals, labels):
        key = paper_key(ev, paper)
        pt = paper_tracking(paper, key)
        lines += [f"## {label}", ""]
        paper_mode = (paper or {}).get("transitions", {}).get(key) if key else None
        if paper_mode and ev.get("transition") and ev.get("transition") != paper_mode:
            lines += [f"The paper column is the paper's {key}, which used the `{paper_mode}` transition.", ""]
        rows = []
        for r in _rows(ev):
            c = round(_num(r["command"]), 6)
            te = f"{_fmt(r.get('tracking_error'))} ± {_fmt(r.get('tracking_error_std'))}"
            fid = _num(r.get("fidelity_error_max"))
            fid_s = "—" if math.isnan(fid) else f"{fid:.3f} {'✓' if fid <= FIDELITY_TARGET else '✗'}"
            expected = r.get("expected_footfall_phase")
            pattern = _fmt_vec(r.get("footfall_phase"))
            if isinstance(expected, list):
                pattern += f" (spec {_fmt_vec(expected)})"
            rows.append(
                [
                    f"{c:g}",
                    te,
                    _fmt(pt.get(c)) if pt else "—",
                    _fmt(r.get("speed")),
                    _fmt(r.get("power"), 1),
                    _fmt(r.get("cot")),
                    _fmt(r.get("period")),
                    _fmt(r.get("stride_period")),
                    _fmt(r.get("fall_rate"), 2),
                    "—" if ev.get("controller_kind") == "end_to_end" or r.get("gait") is None else str(r["gait"]),
                    _fmt_vec(r.get("duty_factor")),
                    pattern,
                    fid_s,
                ]
            )
        lines += _md_table(
            [
                "command (m/s)", "tracking error (m/s)", "paper (m/s)", "speed (m/s)", "power (W)", "COT",
                "CPG period (s)", "stride (s)", "fall rate", "gait", "duty FR/FL/RR/RL",
                "touchdown vs FR, cycles FR/FL/RR/RL", "fidelity error (cycles)",
            ],
            rows,
        )  # fmt: skip
        lines.append("")

    swept = [(ev, label) for ev, label in zip(evals, labels) if ev.get("sweep")]
    if swept:

        def multi(ev: Mapping[str, Any]) -> bool:
            return len(_gait_names(ev, ev["sweep"])) > 1 or "multigait" in str(ev["controller"])

        def base(ev: Mapping[str, Any]) -> str:
            return re.sub(r"[-_](smooth|jump)$", "", str(ev["controller"]))

        multis = [(ev, lbl) for ev, lbl in swept if multi(ev)]
        by_base: dict[str, dict[str, tuple[Mapping[str, Any], str]]] = {}
        for ev, lbl in multis:
            by_base.setdefault(base(ev), {}).setdefault(str(ev.get("transition")), (ev, lbl))
        pairs = {b: modes for b, modes in by_base.items() if {"jump", "smooth"} <= set(modes)}
        title = "## Velocity sweep 0.3 → 1.5 m/s" + (": smooth vs jump transition" if pairs else "")
        lines += [title, ""]
        if pairs:
            lines.append(
                "The paper names the phase jump at a gait change as its main weakness; the smooth mode moves "
                "each leg's phase offset to the new gait's at a bounded rate. Tracking error through the sweep: "
                "mean |v − v_cmd| over the sweep (m/s)."
            )
            lines.append("")
            rows = []
            for b, modes in pairs.items():
                jump, smooth = sweep_error(modes["jump"][0]), sweep_error(modes["smooth"][0])
                rows.append([b, _fmt(jump), _fmt(smooth), _fmt(smooth - jump)])
            lines += _md_table(["controller", "jump (m/s)", "smooth (m/s)", "smooth − jump (m/s)"], rows)
            lines.append("")
        order = sorted(multis, key=lambda p: (base(p[0]), str(p[0].get("transition")))) + [
            p for p in swept if not multi(p[0])
        ]
        rows = []
        for ev, label in order:
            fixed = _column(ev, "tracking_error")
            rows.append(
                [
                    label,
                    str(ev.get("transition", "—")),
                    _fmt(sweep_error(ev)),
                    _fmt(np.nanmean(fixed) if np.isfinite(fixed).any() else math.nan),
                ]
            )
        lines += _md_table(
            ["controller", "transition", "tracking error through the sweep (m/s)", "mean over fixed commands (m/s)"], rows
        )
        lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------


def make_report(evals: list[dict], out_dir: Path | str, paper: Mapping[str, Any] | None = None) -> list[Path]:
    """Write the figures and ``summary.md`` for ``evals`` (eval-result dicts, see the module
    docstring) into ``out_dir``; return the written paths. Figures without data (no sweep, no
    contacts, no CPG, no speed/power points) are skipped. ``paper`` is results/paper.json's content
    (None: no paper numbers)."""
    evals = [validate_eval(ev, f"eval result {i}") for i, ev in enumerate(evals)]
    if not evals:
        raise ReportError("no eval results given")
    if paper:
        check_paper(paper)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    labels = controller_labels(evals)
    colors = [_COLORS[i % len(_COLORS)] for i in range(len(evals))]

    figures: list[Path] = [plot_tracking_error(evals, labels, colors, paper, out / "tracking_error.png")]
    for fig in (
        plot_energy(evals, labels, colors, out / "energy.png"),
        plot_cpg_period(evals, labels, colors, out / "cpg_period.png"),
        plot_sweeps(evals, labels, colors, out / "sweep.png"),
    ):
        if fig is not None:
            figures.append(fig)
    for ev, label in zip(evals, labels):
        fig = plot_contacts(ev, label, out / f"contacts_{_slug(label)}.png")
        if fig is not None:
            figures.append(fig)
    try:  # the robustness curves (hgait eval --robustness), where any result has them
        robust_fig = plot_robustness(evals, labels, colors, out / "robustness.png")
        robust_md = robustness_markdown(evals, labels)
    except ValueError as exc:
        raise ReportError(str(exc)) from None
    if robust_fig is not None:
        figures.append(robust_fig)

    summary = out / "summary.md"
    text = summary_markdown(evals, labels, paper, figures)
    summary.write_text(text + ("\n" + robust_md if robust_md else ""), encoding="utf-8")
    return [*figures, summary]
