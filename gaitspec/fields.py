"""The number types of the spec's fields, bounded by what the kernels hold (float32 floats, int32 counters)."""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import AfterValidator, BeforeValidator, Field, PlainSerializer, WithJsonSchema

from gaitspec.phase import format_phase, parse_phase

LEGS = ("FR", "FL", "RR", "RL")
RATIO_TOL = 1e-6
# What the kernels hold: their floats are float32, their step counters int32.
FLOAT32_MAX = 3.4028234663852886e38
FLOAT32_TINY = 1.1754943508222875e-38  # the smallest normal float32: anything positive below it is ~0 there
INT32_MAX = 2**31 - 1
MAX_ENVS = 1 << 20  # worlds in one process (train.num_envs; hgait eval's and bench's counts too)
MIN_SIM_DT = 1e-5  # s: MuJoCo Warp integrates in float32; a smaller step is lost in the time and the state


def finite(value: float) -> float:
    if not math.isfinite(value):
        raise ValueError("must be a finite number")
    if abs(value) > FLOAT32_MAX:
        raise ValueError(
            f"must be a finite number within float32's range (|x| <= {FLOAT32_MAX:.4g}): the kernels' floats are float32"
        )
    return value


def float32_positive(value: float) -> float:
    if 0 < value < FLOAT32_TINY:
        raise ValueError(
            f"{value:g} is positive but rounds to 0 in the kernels' float32 (give at least {FLOAT32_TINY:.3g})"
        )
    return value


Finite = Annotated[float, AfterValidator(finite)]
Positive = Annotated[float, AfterValidator(finite), Field(gt=0), AfterValidator(float32_positive)]
NonNegative = Annotated[float, AfterValidator(finite), Field(ge=0)]
UnitOpen = Annotated[float, AfterValidator(finite), Field(gt=0, lt=1)]
Phase = Annotated[
    float,
    BeforeValidator(parse_phase),
    AfterValidator(finite),
    PlainSerializer(format_phase, when_used="json-unless-none"),
    # Editors checking against the JSON Schema must accept 'pi', '0.5pi', ... as well as numbers.
    WithJsonSchema(
        {"anyOf": [{"type": "number"}, {"type": "string", "maxLength": 64, "pattern": r"^[-+*/().\s\deEpiπ]+$"}]}
    ),
]


def interval(value: tuple[float, float]) -> tuple[float, float]:
    lo, hi = value
    if not lo < hi:
        raise ValueError(f"interval is empty: lower {lo} must be below upper {hi}")
    return value


Interval = Annotated[tuple[Finite, Finite], AfterValidator(interval)]
