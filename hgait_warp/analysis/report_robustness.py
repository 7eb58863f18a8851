"""The robustness curves of ``hgait report``: tracking error and fall rate against friction, trunk mass,
push size and latency, one curve per controller, and their table (Matplotlib's Agg canvas only).

An eval result's optional ``robustness`` key (``hgait eval --robustness``, ``hgait_warp/analysis/robustness.py``):
``{"push_interval": s, "axes": {axis: [{"value", "tracking_error" m/s, "fall_rate" in [0, 1],
"per_command": [{"command", "tracking_error", "fall_rate"}]}, ...]}}`` with axes ``friction``,
``trunk_mass_scale``, ``push`` (kick speed, m/s) and ``latency`` (physics steps); the tracking error
and fall rate of a condition are means over its commands.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from hgait_warp.analysis.robustness import AXIS_UNITS as AXIS_LABELS


def _value(x: Any) -> float:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else float("nan")


def robustness_axes(ev: Mapping[str, Any], where: str = "eval result") -> dict[str, list[Mapping]]:
    """The ``robustness.axes`` of an eval result ({} without one); ValueError naming what is malformed."""
    block = ev.get("robustness")
    if block is None:
        return {}
    axes = block.get("axes") if isinstance(block, Mapping) else None
    if not isinstance(axes, Mapping):
        raise ValueError(f"{where}: 'robustness' must be an object with 'axes'")
    for axis, rows in axes.items():
        if not isinstance(rows, list) or not all(isinstance(r, Mapping) and "value" in r for r in rows):
            raise ValueError(f"{where}: robustness.axes.{axis} must be a list of objects with a 'value'")
    return dict(axes)


def plot_robustness(evals: Sequence[Mapping], labels: Sequence[str], colors: Sequence[str], path: Path) -> Path | None:
    """One column per axis: tracking error (top) and fall rate (bottom) per condition, a line per
    controller; None when no eval result has robustness curves."""
    curves = [
        (robustness_axes(ev, f"eval result {i}"), label, color)
        for i, (ev, label, color) in enumerate(zip(evals, labels, colors))
    ]
    names = [a for a in AXIS_LABELS if any(a in axes for axes, _, _ in curves)]
    names += sorted({a for axes, _, _ in curves for a in axes} - set(names))
    if not names:
        return None
    fig = Figure(figsize=(3.6 * len(names), 6.2))
    grid = fig.subplots(2, len(names), squeeze=False)
    for col, axis in enumerate(names):
        top, bottom = grid[0, col], grid[1, col]
        for axes, label, color in curves:
            rows = axes.get(axis)
            if not rows:
                continue
            x = np.array([_value(r.get("value")) for r in rows])
            top.plot(x, [_value(r.get("tracking_error")) for r in rows], "-o", color=color, lw=1.6, ms=4, label=label)
            bottom.plot(x, [100 * _value(r.get("fall_rate")) for r in rows], "-o", color=color, lw=1.6, ms=4)
        top.set_title(AXIS_LABELS.get(axis, axis), fontsize=10)
        top.set_ylim(bottom=0)
        bottom.set_ylim(-2, 102)
        bottom.set_xlabel(AXIS_LABELS.get(axis, axis))
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    grid[0, 0].set_ylabel("tracking error |v − v_cmd| (m/s)")
    grid[1, 0].set_ylabel("falls (%)")
    grid[0, 0].legend(fontsize=8)
    fig.suptitle("Robustness: one condition at a time, the rest nominal (means over the fixed commands)")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def robustness_markdown(evals: Sequence[Mapping], labels: Sequence[str]) -> str:
    """A table per axis, rows = conditions, a column per controller with error (m/s) / falls; '' if none."""
    per = [robustness_axes(ev, f"eval result {i}") for i, ev in enumerate(evals)]
    names = [a for a in AXIS_LABELS if any(a in axes for axes in per)]
    if not names:
        return ""
    have = [i for i, axes in enumerate(per) if axes]
    lines = [
        "## Robustness",
        "",
        "Tracking error (m/s, mean over the fixed commands) / falls, one condition at a time, the rest nominal.",
        "",
    ]
    for axis in names:
        values = sorted({_value(r["value"]) for i in have for r in per[i].get(axis, [])})
        header = [AXIS_LABELS[axis], *(labels[i] for i in have)]
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for v in values:
            cells = [f"{v:g}"]
            for i in have:
                row = next((r for r in per[i].get(axis, []) if _value(r["value"]) == v), None)
                err, falls = (
                    (_value(row.get("tracking_error")), _value(row.get("fall_rate"))) if row else (np.nan, np.nan)
                )
                cells.append(
                    "—" if np.isnan(err) else f"{err:.3f} / {falls:.0%}" if not np.isnan(falls) else f"{err:.3f}"
                )
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)
