"""The report's figures: tracking error, energy and COT by speed, CPG period, the velocity sweep and
the contact diagrams, each drawn on matplotlib's Agg canvas (no pyplot state) from eval results."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from hgait_warp.analysis.eval_result import column, fmt, number, numbers, paper_energy, paper_key, paper_tracking
from hgait_warp.analysis.footfalls import footfall_phases
from hgait_warp.analysis.metrics import (
    DEBOUNCE_STEPS,
    ENERGY_BIN_CENTERS,
    ENERGY_BIN_WIDTH,
    LEGS,
    energy_by_speed_bins,
)
from hgait_warp.analysis.velocity_sweep import sweep_tracking_error

MAX_CONTACT_SECONDS = 3.0
COLORS = [
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#7f7f7f",
    "#bcbd22",
]
GAIT_COLORS = ["#a6cee3", "#fdbf6f", "#b2df8a", "#cab2d6", "#fb9a99", "#ffff99"]


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def plot_tracking_error(evals, labels, colors, paper, path: Path) -> Path:
    """Tracking error vs command velocity: ours solid (± std over envs), the paper's dashed. The legend
    names each controller once (its colour) and the two line styles once, beside the axes."""
    from matplotlib.lines import Line2D

    fig = Figure(figsize=(8.6, 4.8))
    ax = fig.add_subplot()
    drawn_paper: set[str] = set()
    handles = []
    for ev, label, color in zip(evals, labels, colors):
        x, y, s = column(ev, "command"), column(ev, "tracking_error"), column(ev, "tracking_error_std")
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
    ax.legend(
        handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False
    )
    return _save(fig, path)


def energy_bins(ev: Mapping[str, Any]) -> dict[str, np.ndarray] | None:
    """An eval's per-env speed/power points in the paper's 0.2 m/s bins (``energy_by_speed_bins``); None
    without points. The figure and the summary's energy tables both read it."""
    pts = [p for p in (ev.get("speed_power") or []) if isinstance(p, Mapping)]
    if not pts:
        return None
    speeds = [number(p.get("speed")) for p in pts]
    powers = [number(p.get("power")) for p in pts]
    cots = [number(p.get("cot")) for p in pts]
    return energy_by_speed_bins(speeds, powers, ENERGY_BIN_CENTERS, ENERGY_BIN_WIDTH, cots=cots)


def plot_energy(evals, labels, colors, paper, path: Path) -> Path | None:
    """Mean power and COT vs measured speed, in the paper's 0.2 m/s bins (0.1 … 1.5 m/s): ours solid,
    the paper's logged energy for each controller's paper row dashed with hollow markers in its colour
    (its COT only where the paper's data gives one)."""
    series = [
        (label, color, ev, b) for ev, label, color in zip(evals, labels, colors) if (b := energy_bins(ev)) is not None
    ]
    if not series:
        return None
    fig = Figure(figsize=(11, 4.4))
    ax_p, ax_c = fig.subplots(1, 2)
    for label, color, _, b in series:
        ax_p.plot(b["center"], b["power"], color=color, marker="o", lw=1.8, label=label)
        ax_c.plot(b["center"], b["cot"], color=color, marker="o", lw=1.8, label=label)
    drawn_paper: set[str] = set()
    for _, color, ev, _ in series:
        key = paper_key(ev, paper, "energy")
        pe = paper_energy(paper, key)
        if pe is None or key in drawn_paper:
            continue
        drawn_paper.add(key)
        style = dict(color=color, ls="--", marker="o", mfc="none", lw=1.2, alpha=0.8, label=f"paper {key}")
        ax_p.plot(pe["center"], pe["power"], **style)
        if np.isfinite(pe["cot"]).any():
            ax_c.plot(pe["center"], pe["cot"], **style)
        for c, w, n in zip(pe["center"], pe["power"], pe["samples"]):
            if np.isfinite(n) and np.isfinite(w):
                ax_p.annotate(f"n={n:.0f}", (c, w), xytext=(4, 4), textcoords="offset points", fontsize=7, color=color)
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
    note = "Empty bins are left out (no env ran at that speed)."
    if drawn_paper:
        mass = number(paper["energy"].get("mass"))
        note += (
            "\nPaper (dashed, hollow): its logged energy, one env and few samples per bin (n: samples where given);"
            f" its COT only where its data gives one{f' (m = {mass:g} kg)' if math.isfinite(mass) else ''}."
        )
    fig.text(0.5, -0.02, note, ha="center", va="top", fontsize=8, style="italic", color="0.35")
    return _save(fig, path)


def plot_cpg_period(evals, labels, colors, path: Path) -> Path | None:
    """The CPG period the high level chose vs command (solid line, dots), and the measured stride
    (open rings on top: a ring around a dot is a stride that kept the CPG's period)."""
    fig = Figure(figsize=(7.5, 4.8))
    ax = fig.add_subplot()
    any_line = any_stride = False
    for ev, label, color in zip(evals, labels, colors):
        x, period, stride = column(ev, "command"), column(ev, "period"), column(ev, "stride_period")
        if np.isfinite(period).any():
            ax.plot(x, period, color=color, marker="o", ms=5, lw=1.8, label=label, zorder=2)
            any_line = True
            if np.isfinite(stride).any():
                ax.plot(x, stride, ls="none", marker="o", ms=11, mfc="none", mec=color, mew=1.5, zorder=3)
                any_stride = True
    if not any_line:
        return None
    if any_stride:
        ax.plot(
            [],
            [],
            ls="none",
            marker="o",
            ms=11,
            mfc="none",
            mec="gray",
            mew=1.5,
            label="rings: measured stride (FR touchdowns)",
        )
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


def gait_names(ev: Mapping[str, Any], sweep: Mapping[str, Any]) -> list[str]:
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
        return number(sweep["tracking_error"])
    alive = sweep.get("alive")
    cmd, vel = numbers(sweep["command"]), numbers(sweep["velocity"])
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
        t, cmd, vel = numbers(sw["time"]), numbers(sw["command"]), numbers(sw["velocity"])
        codes = numbers(sw.get("gait"))
        names = gait_names(ev, sw)
        handles = []
        shade = ev.get("controller_kind") != "end_to_end"
        if shade and codes.size == t.size and t.size and np.isfinite(codes).all() and (codes >= 0).any():
            seen = set()
            dt = float(t[1] - t[0]) if t.size > 1 else 0.0
            for s, e, code in _spans(codes.astype(int)):
                if code < 0:
                    continue
                gcolor = GAIT_COLORS[code % len(GAIT_COLORS)]
                ax_v.axvspan(t[s], t[e - 1] + dt, color=gcolor, alpha=0.35, lw=0)
                if code not in seen:
                    seen.add(code)
                    name = names[code] if code < len(names) else f"gait {code}"
                    handles.append(Patch(color=gcolor, alpha=0.5, label=name))
        (lc,) = ax_v.plot(t, cmd, color="k", ls="--", lw=1.4, label="command")
        (lv,) = ax_v.plot(t, vel, color=color, lw=1.4, label="measured")
        ax_v.set_xlabel("time (s)")
        ax_v.set_ylabel("forward velocity (m/s)")
        ax_v.set_title(f"{label}: velocity tracking through the sweep (mean |v − v_cmd| = {fmt(sweep_error(ev))} m/s)")
        ax_v.grid(alpha=0.3)
        ax_v.legend(handles=[lc, lv, *handles], fontsize=8, loc="upper left")
        period = numbers(sw.get("period"))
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


def plot_contacts(
    ev: Mapping[str, Any], label: str, path: Path, max_seconds: float = MAX_CONTACT_SECONDS
) -> Path | None:
    """The appendix's contact plot: a horizontal bar per leg (FR, FL, RR, RL from the top) where
    the foot is on the ground, one panel per trace (gait or command)."""
    contacts = ev.get("contacts") or {}
    if not contacts:
        return None
    fig = Figure(figsize=(10, 1.9 * len(contacts) + 0.6))
    axes = fig.subplots(len(contacts), 1, squeeze=False)[:, 0]
    for ax, (name, entry) in zip(axes, contacts.items()):
        dt = number(entry["dt"])
        c = np.asarray(entry["contact"], dtype=bool).reshape(-1, 4)
        c = c[: max(int(round(max_seconds / dt)), 1)]
        for row in range(len(LEGS)):
            col = c[:, row]
            runs = [(s * dt, (e - s) * dt) for s, e, v in _spans(col.astype(int)) if v == 1]
            ax.broken_barh(runs, (len(LEGS) - 1 - row - 0.35, 0.7), facecolor="#333333")
        ax.set_yticks(range(len(LEGS)))
        ax.set_yticklabels(LEGS[::-1])
        ax.set_ylim(-0.6, len(LEGS) - 0.4)
        ax.set_xlim(0, max(c.shape[0] * dt, dt))
        ax.set_xlabel("time (s)")
        ax.set_ylabel("leg")
        foot = footfall_phases(c, dt, debounce_steps=DEBOUNCE_STEPS)
        pattern = " ".join(f"{leg} {fmt(p, 2)}" for leg, p in zip(LEGS[1:], foot.phase[1:]))
        ax.set_title(
            f"{name}: touchdown phase vs FR (cycles): {pattern}; stride {fmt(foot.stride_period, 2)} s", fontsize=9
        )
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(f"{label}: foot contacts (black = stance)")
    fig.tight_layout()
    return _save(fig, path)
