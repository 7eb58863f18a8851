"""Results over seeds: what one spec gives across its training seeds, as median and range, so that a claim
names its spread rather than its best draw (hgait sweep --seeds, hgait report, results/seeds/)."""

from __future__ import annotations

import statistics
from collections.abc import Sequence

from pydantic import BaseModel, ConfigDict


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
    """Indices of evals that are one controller trained from several seeds: same controller name, spec and
    transition (a group needs two or more)."""
    groups: dict[tuple, list[int]] = {}
    for i, ev in enumerate(evals):
        groups.setdefault((ev.get("controller"), ev.get("spec"), ev.get("transition")), []).append(i)
    return [members for members in groups.values() if len(members) > 1]


def seeds_markdown(evals: Sequence[dict], paper_rows: Sequence[dict[float, float]]) -> list[str]:
    """Markdown lines: per group of seeds, each command's tracking error and power as median [min–max], beside
    the paper's (``paper_rows[i]``: {command: the paper's error} for eval i), and how many seeds beat it."""
    lines: list[str] = []
    for members in seed_groups(evals):
        first = evals[members[0]]
        seeds = [evals[i].get("seed") for i in members]
        lines += [f"## {first.get('controller')} over {len(members)} seeds ({', '.join(map(str, seeds))})", ""]
        by_command: dict[float, list[dict]] = {}
        for i in members:
            for row in evals[i]["per_command"]:
                by_command.setdefault(round(float(row["command"]), 6), []).append(row)
        paper = paper_rows[members[0]]
        rows = []
        for c in sorted(by_command):
            errors = [r["tracking_error"] for r in by_command[c] if r.get("tracking_error") is not None]
            power = [r["power"] for r in by_command[c] if r.get("power") is not None]
            ref = paper.get(c)
            beat = "—" if ref is None else f"{sum(e < ref for e in errors)}/{len(errors)}"
            rows.append(
                [
                    f"{c:g}",
                    Spread.of(errors).text(),
                    "—" if ref is None else f"{ref:.3f}",
                    beat,
                    Spread.of(power).text(1),
                ]
            )
        header = [
            "command (m/s)",
            "tracking error (m/s), median [min–max]",
            "paper (m/s)",
            "seeds better than the paper",
            "power (W), median [min–max]",
        ]
        lines += ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        lines.append("")
    return lines
