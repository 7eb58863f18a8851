"""Results over seeds: what one spec gives across its training seeds, as median and range, so that a claim
names its spread rather than its best draw (hgait sweep --seeds, hgait report, results/seeds/)."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

from pydantic import BaseModel, ConfigDict

from hgait_warp.analysis.eval_result import command_key, number
from hgait_warp.analysis.metrics import FIDELITY_TARGET


class Spread(BaseModel):
    """Median and range of one number over seeds."""

    model_config = ConfigDict(frozen=True)

    n: int
    median: float | None
    min: float | None
    max: float | None

    @classmethod
    def of(cls, values: Sequence[float]) -> Spread:
        values = [float(v) for v in values]
        if not values:
            return cls(n=0, median=None, min=None, max=None)
        return cls(n=len(values), median=statistics.median(values), min=min(values), max=max(values))

    def text(self, digits: int = 3) -> str:
        """``median [min–max]`` (one value alone when n is 1; – when none)."""
        if not self.n:
            return "–"
        if self.n == 1:
            return f"{self.median:.{digits}f}"
        return f"{self.median:.{digits}f} [{self.min:.{digits}f}–{self.max:.{digits}f}]"


def spread(values: Sequence[float]) -> dict:
    """The spread of ``values`` as plain data (JSON)."""
    return Spread.of(values).model_dump()


def seed_groups(evals: Sequence[dict]) -> list[list[int]]:
    """Indices of evals that are one controller trained from several seeds: same folder of seeds (``seed_group``,
    set by ``load_eval_file``), controller name, spec and transition (a group needs two or more)."""
    groups: dict[tuple, list[int]] = {}
    for i, ev in enumerate(evals):
        key = (ev.get("seed_group"), ev.get("controller"), ev.get("spec"), ev.get("transition"))
        groups.setdefault(key, []).append(i)
    return [members for members in groups.values() if len(members) > 1]


def seeds_markdown(evals: Sequence[dict], paper_rows: Sequence[dict[float, float]]) -> list[str]:
    """Markdown lines: per group of seeds, each command's tracking error, power, CPG period and footfall fidelity
    error as median [min–max], beside the paper's (``paper_rows[i]``: {command: the paper's error} for eval i),
    how many seeds beat the paper and keep the footfall bar, then which seeds beat the paper at every command."""
    lines: list[str] = []
    for members in seed_groups(evals):
        first = evals[members[0]]
        seeds = [evals[i].get("seed") for i in members]
        where = f" in `{first['seed_group']}`" if first.get("seed_group") else ""
        lines += [f"## {first.get('controller')} over {len(members)} seeds ({', '.join(map(str, seeds))}){where}", ""]
        by_command: dict[float, list[dict]] = {}
        for i in members:
            for row in evals[i]["per_command"]:
                by_command.setdefault(command_key(row["command"]), []).append(row)
        paper = paper_rows[members[0]]
        rows = []
        for c in sorted(by_command):
            errors = _values(by_command[c], "tracking_error")
            fidelity = _values(by_command[c], "fidelity_error_max")
            ref = paper.get(c)
            rows.append(
                [
                    f"{c:g}",
                    Spread.of(errors).text(),
                    "—" if ref is None else f"{ref:.3f}",
                    "—" if ref is None else f"{sum(e < ref for e in errors)}/{len(errors)}",
                    Spread.of(_values(by_command[c], "power")).text(1),
                    Spread.of(_values(by_command[c], "period")).text(2),
                    Spread.of(fidelity).text(2),
                    f"{sum(f <= FIDELITY_TARGET for f in fidelity)}/{len(fidelity)}" if fidelity else "—",
                ]
            )
        header = [
            "command (m/s)",
            "tracking error (m/s), median [min–max]",
            "paper (m/s)",
            "seeds better than the paper",
            "power (W), median [min–max]",
            "CPG period (s)",
            "fidelity error (cycles)",
            f"seeds within {FIDELITY_TARGET} cycle",
        ]
        lines += ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        everywhere = [seed for seed, i in zip(seeds, members) if _beats_everywhere(evals[i], paper)]
        if paper:
            word = "seed" if len(everywhere) == 1 else "seeds"
            named = f" ({word} {', '.join(map(str, everywhere))})" if everywhere else ""
            lines += ["", f"Seeds better than the paper at every command: {len(everywhere)}/{len(members)}{named}."]
        lines.append("")
    return lines


def _values(rows: Sequence[dict], key: str) -> list[float]:
    """The finite numbers of ``key`` over ``rows`` (null and missing left out)."""
    return [v for v in (number(r.get(key)) for r in rows) if math.isfinite(v)]


def _beats_everywhere(ev: dict, paper: dict[float, float]) -> bool:
    """Every command the paper reports is tracked better than the paper's (a missing command fails: NaN)."""
    ours = {command_key(r["command"]): number(r.get("tracking_error")) for r in ev["per_command"]}
    return all(ours.get(c, math.nan) < ref for c, ref in paper.items())
