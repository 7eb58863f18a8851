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
