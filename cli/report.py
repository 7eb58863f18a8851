"""``hgait report``: the paper's figures and a Markdown summary from ``hgait eval`` results.

Needs only NumPy and matplotlib (no Warp, MuJoCo or torch)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, NoReturn, Optional

import typer


def _usage_error(message: str) -> NoReturn:
    typer.echo(f"hgait report: error: {message}", err=True)
    raise typer.Exit(2)


def report(
    evals: Annotated[
        Optional[list[Path]],
        typer.Argument(
            help="Eval results: eval.json files (from hgait eval --json) or folders holding one.", show_default=False
        ),
    ] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the PNGs and summary.md.")] = Path("report"),
    paper: Annotated[
        Optional[Path],
        typer.Option("--paper", help="The paper's numbers (default: the paper's numbers shipped with hgait)."),
    ] = None,
) -> None:
    """Figures (tracking error, energy and COT by speed, CPG period, velocity sweep, contact
    diagrams) and summary.md comparing our numbers with the paper's."""
    from hgait_warp.analysis.report import ReportError, load_eval_file, load_paper, make_report

    if not evals:
        _usage_error("give at least one eval.json file or folder")
    try:
        results = [ev for path in evals for ev in load_eval_file(path)]
        paper_data = load_paper(paper)
        written = make_report(results, out, paper_data)
    except ReportError as exc:
        _usage_error(str(exc).replace("\n", " "))
    except OSError as exc:
        _usage_error(f"cannot write to {out}: {exc.strerror or exc}")
    for path in written:
        typer.echo(str(path))
