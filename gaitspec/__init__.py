"""gaitspec: declarative gait experiments for hgait (pydantic; no Warp, MuJoCo or torch)."""

from gaitspec.catalogue import CATALOGUE, gait
from gaitspec.costs import Costs, Curriculum
from gaitspec.io import Problem, SpecError, dump_spec, load_spec, save_spec, spec_from_yaml
from gaitspec.learning import Policy, PolicyNet, Ppo, RandomPeriod, Train
from gaitspec.models import LEGS, Band, Command, Cpg, Gait, GaitSpec, Robot, Timing, Transition
from gaitspec.overrides import OverrideError, apply_overrides
from gaitspec.phase import PhaseSyntaxError, format_phase, parse_phase
from gaitspec.randomization import ObservationNoise, Pushes, Randomization

__all__ = [
    "CATALOGUE",
    "LEGS",
    "OverrideError",
    "Band",
    "Command",
    "Costs",
    "Cpg",
    "Curriculum",
    "Gait",
    "GaitSpec",
    "PhaseSyntaxError",
    "Policy",
    "Problem",
    "SpecError",
    "PolicyNet",
    "Ppo",
    "ObservationNoise",
    "Pushes",
    "RandomPeriod",
    "Randomization",
    "Robot",
    "Timing",
    "Train",
    "Transition",
    "apply_overrides",
    "dump_spec",
    "format_phase",
    "gait",
    "load_spec",
    "parse_phase",
    "save_spec",
    "spec_from_yaml",
]
