"""The spec's ``costs:`` and ``curriculum:`` sections: the paper's ten cost terms and the cost curriculum."""

from __future__ import annotations

import math
from typing import ClassVar, Literal

from pydantic import Field, model_validator

from gaitspec.fields import NonNegative, Positive, UnitOpen
from gaitspec.strict import Strict


class Term(Strict):
    weight: NonNegative
    initial_weight: NonNegative | None = Field(
        None,
        description="the term's weight while k_c is at k_c0, moved to `weight` as the cost curriculum raises k_c: "
        "w = weight + (initial_weight - weight) * max(0, (1 - k_c) / (1 - k_c0)) (our design: e.g. the footfall "
        "pattern set early and eased, or a price raised once a gait is found); None: `weight` throughout (the paper)",
    )


class FootClearance(Term):
    target_height: Positive = Field(0.07, description="desired swing-foot height p̂_f,z, m")


class Costs(Strict):
    """The paper's ten cost terms c1..c10 (appendix), their weights w1..w10 and parameters."""

    angular_velocity: Term = Term(weight=120.0)  # c1
    linear_velocity: Term = Term(weight=500.0)  # c2
    torque: Term = Term(weight=0.5)  # c3
    joint_speed: Term = Term(weight=0.02)  # c4
    foot_vertical_velocity: Term = Term(weight=1.0)  # c5
    foot_clearance: FootClearance = FootClearance(weight=1.5e4)  # c6
    foot_slip: Term = Term(weight=200.0)  # c7
    orientation: Term = Term(weight=100.0)  # c8
    smoothness: Term = Term(weight=0.5)  # c9
    leg_phase: Term = Term(weight=300.0)  # c10
    contact_height: Positive = Field(0.03, description="a foot counts as in contact only below this height, m")
    angular_kernel_sharpness: Positive = Field(10.0, description="K_angular(x) = -1/(e^{ax} + 2 + e^{-ax})")
    linear_kernel_sharpness: tuple[Positive, Positive] = Field(
        (1.0, 10.0), description="K_linear(x) = -sum_a 1/(e^{ax} + 2 + e^{-ax})"
    )
    linear_velocity_error: Literal["full", "forward"] = Field(
        "full",
        description="c2's x: 'full' = |v - v^|_1 over the base's world x, y and z velocity (the paper's Eq. 13); "
        "'forward' = |v_x - v_cmd| alone (the paper's public code), which does not count a bound's bounce",
    )
    joint_speed_norm: Literal["squared", "abs"] = Field(
        "squared",
        description="c4's sum over the joints: 'squared' = sum qd^2 (the paper's Eq. 15); 'abs' = sum |qd| (the paper's "
        "public code, whose weight 0.02/clip(2.5v - 4, 0.1, 1) is 0.2 over the whole command range)",
    )
    torque_norm: Literal["l2", "power"] = Field(
        "l2",
        description="c3: 'l2' = ||tau|| (the paper); 'power' = sum |tau * qd| over the joints, the mechanical power in W "
        "that the paper's energy figures measure (our design: it prices what the evaluation reports)",
    )
    time_scale: Positive = Field(0.0025, description="every step's cost is multiplied by this (the paper's sim dt)")
    termination_penalty: NonNegative = Field(10.0, description="reward -penalty on a fall (non-foot ground contact)")

    TERMS: ClassVar[tuple[str, ...]] = (
        "angular_velocity",
        "linear_velocity",
        "torque",
        "joint_speed",
        "foot_vertical_velocity",
        "foot_clearance",
        "foot_slip",
        "orientation",
        "smoothness",
        "leg_phase",
    )

    def weights(self) -> tuple[float, ...]:
        """w1..w10 in the paper's order: each term's weight once k_c reaches 1."""
        return tuple(getattr(self, name).weight for name in self.TERMS)

    def weight_ease(self) -> tuple[float, ...]:
        """initial_weight - weight per term (0 where unset): what the curriculum moves out as k_c rises."""
        terms = [getattr(self, name) for name in self.TERMS]
        return tuple(0.0 if t.initial_weight is None else t.initial_weight - t.weight for t in terms)


class Curriculum(Strict):
    """The cost curriculum: k_c <- k_c ** rate once per iteration, so k_c(n) = k_c0 ** (rate ** n)."""

    k_c0: UnitOpen = Field(0.3, description="initial cost scale k_c")
    k_d: UnitOpen = Field(0.999, description="schedule 'iteration': k_c <- k_c ** k_d once per iteration")
    schedule: Literal["iteration", "budget"] = Field(
        "iteration",
        description="'iteration': the paper's fixed k_d, which needs its 10 000 iterations to bring k_c near 1; "
        "'budget': the rate is chosen so that k_c reaches k_c_final at the end of train.iterations",
    )
    k_c_final: UnitOpen = Field(0.97, description="schedule 'budget': k_c after train.iterations iterations")

    @model_validator(mode="after")
    def _final_above_start(self) -> Curriculum:
        if self.schedule == "budget" and not self.k_c_final > self.k_c0:
            raise ValueError(f"k_c_final ({self.k_c_final}) must exceed k_c0 ({self.k_c0}) for the budget schedule")
        return self

    def rate(self, iterations: int) -> float:
        """The per-iteration exponent of a run of ``iterations`` iterations."""
        if self.schedule == "iteration":
            return self.k_d
        return (math.log(self.k_c_final) / math.log(self.k_c0)) ** (1.0 / iterations)

    def advance(self, k_c: float, done: int, iterations: int) -> float:
        """k_c after iteration ``done`` + 1 of a run of ``iterations`` iterations. 'budget': the exponent
        that takes this k_c to k_c_final in the iterations left (``rate`` when nothing changed), so a run
        resumed under another budget still ends at k_c_final; past the budget k_c stays."""
        if self.schedule == "iteration":
            return k_c**self.k_d
        left = iterations - done
        if left <= 0 or k_c >= self.k_c_final:
            return k_c
        return k_c ** ((math.log(self.k_c_final) / math.log(k_c)) ** (1.0 / left))
