"""gaitspec: declarative gait experiments for hgait (pydantic; no Warp, MuJoCo or torch)."""

from gaitspec.catalogue import CATALOGUE, gait
from gaitspec.models import (
    LEGS,
    Band,
    Command,
    Costs,
    Cpg,
    Curriculum,
    Gait,
    GaitSpec,
    Policy,
    PolicyNet,
    Ppo,
    Robot,
    Timing,
    Train,
    Transition,
)
from gaitspec.phase import PhaseSyntaxError, format_phase, parse_phase

__all__ = [
    "CATALOGUE",
    "LEGS",
    "Band",
    "Command",
    "Costs",
    "Cpg",
    "Curriculum",
    "Gait",
    "GaitSpec",
    "PhaseSyntaxError",
    "Policy",
    "PolicyNet",
    "Ppo",
    "Robot",
    "Timing",
    "Train",
    "Transition",
    "format_phase",
    "gait",
    "parse_phase",
]
