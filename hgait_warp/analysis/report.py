"""``hgait report``: the paper's figures (PNG) and a Markdown summary from eval results.

Matplotlib only (the Agg canvas, no pyplot state); no Warp, MuJoCo or torch. An eval result follows
``eval_result.EvalResult`` (what ``hgait eval --json`` writes); the paper's numbers follow
``eval_result.Paper`` and ship with the package (``paper.json``).
"""

from __future__ import annotations

import glob
import json
import re
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from hgait_warp.analysis.eval_result import ReportError, check_paper, controller_labels, validate_eval
from hgait_warp.analysis.report_figures import (
    COLORS,
    plot_contacts,
    plot_cpg_period,
    plot_energy,
    plot_sweeps,
    plot_tracking_error,
)
from hgait_warp.analysis.report_markdown import summary_markdown
from hgait_warp.analysis.report_robustness import plot_robustness, robustness_markdown

__all__ = ["ReportError", "controller_labels", "load_eval_file", "load_paper", "make_report", "validate_eval"]

PAPER_DATA = "paper.json"  # package data of hgait_warp.analysis (results/paper.json is the same file)


def load_eval_file(path: Path) -> list[dict[str, Any]]:
    """Eval results from one JSON file (an object, or a list of objects) or a folder holding
    ``eval.json`` (else every ``**/eval.json`` under it, each tagged with the folder as its ``seed_group``, so that
    two folders of seeds of one spec stay two groups). Raises ReportError for anything missing or invalid."""
    path = Path(path)
    if path.is_dir():
        if (path / "eval.json").is_file():
            files = [path / "eval.json"]
        else:  # glob.glob follows linked folders (results/seeds/ links each seed to where it was trained)
            files = sorted(Path(f) for f in glob.glob(str(path / "**" / "eval.json"), recursive=True))
        if not files:
            raise ReportError(f"{path}: no eval.json in this folder")
    elif path.is_file():
        files = [path]
    else:
        raise ReportError(f"{path}: no such file or folder")
    group = str(path) if path.is_dir() and files != [path / "eval.json"] else None
    out = []
    for f in files:
        try:
            data = json.loads(f.read_text())
        except UnicodeDecodeError:  # a controller.pt or a figure given by mistake
            raise ReportError(f"{f}: not an eval result (not UTF-8 text; hgait eval writes eval.json)") from None
        except OSError as exc:
            raise ReportError(f"{f}: cannot read: {exc.strerror or exc}") from None
        except json.JSONDecodeError as exc:
            raise ReportError(f"{f}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
        items = data if isinstance(data, list) else [data]
        for i, item in enumerate(items):
            ev = validate_eval(item, f"{f}" + (f"[{i}]" if isinstance(data, list) else ""))
            if group is not None:
                ev.setdefault("seed_group", group)
            out.append(ev)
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


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "controller"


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
    colors = [COLORS[i % len(COLORS)] for i in range(len(evals))]

    figures: list[Path] = [plot_tracking_error(evals, labels, colors, paper, out / "tracking_error.png")]
    for fig in (
        plot_energy(evals, labels, colors, paper, out / "energy.png"),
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
