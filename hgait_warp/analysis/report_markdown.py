"""The report's Markdown summary: our numbers beside the paper's, per controller and command."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hgait_warp.analysis.eval_result import (
    column,
    commands_with_period_parked,
    fmt,
    number,
    numbers,
    paper_energy,
    paper_key,
    paper_tracking,
    rows_by_command,
)
from hgait_warp.analysis.metrics import ENERGY_BIN_WIDTH, FIDELITY_TARGET
from hgait_warp.analysis.report_figures import energy_bins, gait_names, sweep_error
from hgait_warp.analysis.seeds import seeds_markdown
from hgait_warp.analysis.velocity_sweep import CHANGE_WINDOW, SWEEP_START, sweep_at_changes


def _fmt_vec(v: Any, digits: int = 2) -> str:
    a = numbers(v) if isinstance(v, list) else np.zeros(0)
    return "—" if a.size == 0 or np.isnan(a).all() else " / ".join(fmt(x, digits) for x in a)


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def energy_markdown(evals, labels, paper) -> list[str]:
    """Per controller with speed/power points: our mean power per 0.2 m/s bin of measured speed (the energy
    figure's bins) beside the paper's logged power for its row, their ratio, and both COTs."""
    items = [(ev, label, b) for ev, label in zip(evals, labels) if (b := energy_bins(ev)) is not None]
    if not items:
        return []
    lines = [
        "## Energy by measured speed: ours vs the paper",
        "",
        f"Mean power Σ|τ·q̇| (W) per {ENERGY_BIN_WIDTH:g} m/s bin of measured speed, as in energy.png: ours over "
        "the envs whose mean speed falls in the bin; the paper's from its logged energy (one env, few samples per "
        "bin; n where its data gives the count), its COT only where given. Ratio: ours / paper.",
        "",
    ]
    for ev, label, b in items:
        key = paper_key(ev, paper, "energy")
        theirs = _paper_on_bins(paper_energy(paper, key), b["center"])
        header = ["speed bin (m/s)", "envs", "ours (W)"]
        header += [f"paper {key} (W)", "ours / paper", "COT ours", "COT paper"] if theirs else ["COT ours"]
        rows = []
        for i, c in enumerate(b["center"]):
            if not b["count"][i] and not (theirs and math.isfinite(theirs["power"][i])):
                continue
            row = [f"{c - ENERGY_BIN_WIDTH / 2:.1f}–{c + ENERGY_BIN_WIDTH / 2:.1f}", str(b["count"][i])]
            row.append(fmt(b["power"][i], 0))
            if theirs:
                power, n = theirs["power"][i], theirs["samples"][i]
                row.append(fmt(power, 0) + (f" (n={n:.0f})" if math.isfinite(n) else ""))
                row.append(fmt(b["power"][i] / power if power > 0 else math.nan, 2))
            row.append(fmt(b["cot"][i], 2))
            if theirs:
                row.append(fmt(theirs["cot"][i], 2))
            rows.append(row)
        lines += [f"### {label}", ""] + _md_table(header, rows) + [""]
    return lines


def _paper_on_bins(pe: Mapping[str, Any] | None, centers: np.ndarray) -> dict[str, np.ndarray]:
    """The paper's energy row (``paper_energy``) on our bins: NaN in a bin it has no data for or does not
    share with ours (same centre and width); empty without a row."""
    if pe is None:
        return {}
    same_width = math.isclose(pe["width"], ENERGY_BIN_WIDTH)
    index = {round(float(c), 6): j for j, c in enumerate(pe["center"])} if same_width else {}
    at = [index.get(round(float(c), 6)) for c in centers]
    return {k: np.array([pe[k][j] if j is not None else math.nan for j in at]) for k in ("power", "cot", "samples")}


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
        listed = [
            ", ".join(f"{k}: {v}" for k, v in block.items()) if isinstance(block, Mapping) else "—"
            for block in (ev.get("provenance"), ev.get("evaluation"))
        ]
        meta = [str(ev.get(k, "—")) for k in ("spec", "controller_kind", "transition")]
        rows.append([label, *meta, *listed])
    lines += _md_table(["controller", "spec", "kind", "transition", "provenance (training)", "evaluation"], rows)
    lines.append("")

    # our tracking error against the paper's, one column pair per controller
    commands = sorted({round(number(r["command"]), 6) for ev in evals for r in ev["per_command"]})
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
                ours = {round(number(r["command"]), 6): r for r in item["per_command"]}
                row.append(fmt(ours[c]["tracking_error"]) if c in ours else "—")
            else:
                row.append(fmt(paper_tracking(paper, item).get(c)))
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
        parked = {round(c, 6) for c in commands_with_period_parked(ev) or ()}
        for r in rows_by_command(ev):
            c = round(number(r["command"]), 6)
            te = f"{fmt(r.get('tracking_error'))} ± {fmt(r.get('tracking_error_std'))}"
            fid = number(r.get("fidelity_error_max"))
            fid_s = "—" if math.isnan(fid) else f"{fid:.3f} {'✓' if fid <= FIDELITY_TARGET else '✗'}"
            expected = r.get("expected_footfall_phase")
            pattern = _fmt_vec(r.get("footfall_phase"))
            if isinstance(expected, list):
                pattern += f" (spec {_fmt_vec(expected)})"
            rows.append(
                [
                    f"{c:g}",
                    te,
                    fmt(pt.get(c)) if pt else "—",
                    fmt(r.get("speed")),
                    fmt(r.get("power"), 1),
                    fmt(r.get("cot")),
                    fmt(r.get("period")) + (" (at clamp)" if c in parked else ""),
                    fmt(r.get("stride_period")),
                    fmt(r.get("fall_rate"), 2),
                    "—" if ev.get("controller_kind") == "end_to_end" or r.get("gait") is None else str(r["gait"]),
                    _fmt_vec(r.get("duty_factor")),
                    pattern,
                    fid_s,
                ]
            )
        lines += _md_table(
            [
                "command (m/s)",
                "tracking error (m/s)",
                "paper (m/s)",
                "speed (m/s)",
                "power (W)",
                "COT",
                "CPG period (s)",
                "stride (s)",
                "fall rate",
                "gait",
                "duty FR/FL/RR/RL",
                "touchdown vs FR, cycles FR/FL/RR/RL",
                "fidelity error (cycles)",
            ],
            rows,
        )
        lines.append("")

    lines += energy_markdown(evals, labels, paper)

    swept = [(ev, label) for ev, label in zip(evals, labels) if ev.get("sweep")]
    if swept:

        def multi(ev: Mapping[str, Any]) -> bool:
            return len(gait_names(ev, ev["sweep"])) > 1 or "multigait" in str(ev["controller"])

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
                rows.append([b, fmt(jump), fmt(smooth), fmt(smooth - jump)])
            lines += _md_table(["controller", "jump (m/s)", "smooth (m/s)", "smooth − jump (m/s)"], rows)
            lines.append("")
        order = sorted(multis, key=lambda p: (base(p[0]), str(p[0].get("transition")))) + [
            p for p in swept if not multi(p[0])
        ]
        rows = []
        for ev, label in order:
            fixed = column(ev, "tracking_error")
            split = sweep_at_changes(ev["sweep"])
            rows.append(
                [
                    label,
                    str(ev.get("transition", "—")),
                    fmt(sweep_error(ev)),
                    fmt(split["from_rest"]),
                    fmt(split["at_changes"]) if split["changes"] else "—",
                    fmt(split["between_changes"]),
                    fmt(np.nanmean(fixed) if np.isfinite(fixed).any() else math.nan),
                ]
            )
        lines += _md_table(
            [
                "controller",
                "transition",
                "tracking error through the sweep (m/s)",
                f"its first {SWEEP_START:g} s, from rest",
                f"within {CHANGE_WINDOW:g} s of a gait change",
                "the rest",
                "mean over fixed commands (m/s)",
            ],
            rows,
        )
        lines += [
            "",
            f"The sweep's error in its first {SWEEP_START:g} s (the start from standing), within {CHANGE_WINDOW:g} s "
            "of a gait change after that, and in the rest (over the trace's mean velocity): the second against the "
            "third is what the transitions cost beyond walking the ramp.",
            "",
        ]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
