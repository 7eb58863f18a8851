"""Named gaits: the paper's three (trot, pace, bound) and two it did not train (walk, pronk).

Phase vectors are CPG offsets C_i in radians, legs in the order [FR, FL, RR, RL]; legs whose
offsets are equal swing together.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

from gaitspec.models import Gait

PI = math.pi

CATALOGUE: dict[str, Gait] = {
    "trot": Gait(phase=(PI, 0.0, 0.0, PI), description="diagonal pairs together (paper, Table I)"),
    "pace": Gait(phase=(PI, 0.0, PI, 0.0), description="lateral pairs together (paper, Table I)"),
    "bound": Gait(phase=(PI, PI, 0.0, 0.0), description="front pair, then hind pair (paper, Table I)"),
    "walk": Gait(phase=(0.0, PI, 1.5 * PI, 0.5 * PI), description="four-beat walk (the paper's code)"),
    "pronk": Gait(phase=(0.0, 0.0, 0.0, 0.0), description="all four legs together"),
}


def gait(name: str) -> Gait:
    """A copy of a catalogue gait, by name."""
    try:
        return CATALOGUE[name].model_copy(deep=True)
    except KeyError:
        raise KeyError(f"no gait {name!r} in the catalogue (known: {', '.join(CATALOGUE)})") from None


def paper_spec(name: str) -> Path:
    """The spec file ``name`` (e.g. ``multigait``) of the experiments shipped with hgait (``specs/``,
    package data of gaitspec)."""
    return Path(str(resources.files("gaitspec").joinpath("specs", f"{name}.yaml")))
