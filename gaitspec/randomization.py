"""The spec's ``randomization:`` section: domain randomisation of the robot and floor, and perturbations.

Every field is off by default (the paper trains one nominal robot on flat ground), so a spec without
the section is the paper's and keeps its hash. Each world draws its own values uniformly from the
ranges at every reset (seeded by the run's seed: reproducible); pushes and observation noise are drawn
during the episode. A range ``[lo, hi]`` may be a single value (``lo == hi``): that is how ``hgait eval``
holds a condition fixed.
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar

from pydantic import AfterValidator, Field

from gaitspec.strict import Strict

MAX_LATENCY = 16  # physics steps a joint target can be delayed (the ring buffer per world)
MAX_COM_OFFSET = 0.2  # m: beyond the trunk's half length the payload is not on the trunk
MAX_FRICTION = 5.0


def _range(value: tuple[float, float]) -> tuple[float, float]:
    lo, hi = value
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError("bounds must be finite numbers")
    if lo > hi:
        raise ValueError(f"range is empty: lower {lo} must not exceed upper {hi}")
    return value


def _bounded(lo_min: float | None = None, hi_max: float | None = None, strict_lo: bool = False, what: str = ""):
    """A physical bound on a range: lower > lo_min (or >= without ``strict_lo``), upper <= hi_max."""

    def check(value: tuple[float, float]) -> tuple[float, float]:
        lo, hi = value
        if lo_min is not None and (lo <= lo_min if strict_lo else lo < lo_min):
            raise ValueError(f"{what} lower bound {lo} must be {'above' if strict_lo else 'at least'} {lo_min:g}")
        if hi_max is not None and hi > hi_max:
            raise ValueError(f"{what} upper bound {hi} must be at most {hi_max:g}")
        return value

    return AfterValidator(check)


Range = Annotated[tuple[float, float], AfterValidator(_range)]
PositiveRange = Annotated[Range, _bounded(0.0, strict_lo=True, what="a scale's")]
FrictionRange = Annotated[Range, _bounded(0.0, MAX_FRICTION, strict_lo=True, what="friction's")]
OffsetRange = Annotated[Range, _bounded(-MAX_COM_OFFSET, MAX_COM_OFFSET, what="the offset's")]
SpeedRange = Annotated[Range, _bounded(0.0, 10.0, what="the kick speed's")]
NoiseStd = Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)]


def _latency(value: tuple[int, int]) -> tuple[int, int]:
    lo, hi = value
    if lo > hi:
        raise ValueError(f"range is empty: lower {lo} must not exceed upper {hi}")
    return value


LatencyRange = Annotated[
    tuple[Annotated[int, Field(ge=0, le=MAX_LATENCY)], Annotated[int, Field(ge=0, le=MAX_LATENCY)]],
    AfterValidator(_latency),
]


class ObservationNoise(Strict):
    """Standard deviation of the Gaussian noise added to each group of the robot's observations."""

    base_height: NoiseStd = Field(0.0, description="trunk height, m")
    up: NoiseStd = Field(0.0, description="gravity direction in the trunk frame (unit vector)")
    joint_pos: NoiseStd = Field(0.0, description="joint angles, rad")
    lin_vel: NoiseStd = Field(0.0, description="trunk linear velocity, trunk frame, m/s")
    ang_vel: NoiseStd = Field(0.0, description="trunk angular velocity, trunk frame, rad/s")
    joint_vel: NoiseStd = Field(0.0, description="joint velocities, rad/s")

    GROUPS: ClassVar[tuple[str, ...]] = ("base_height", "up", "joint_pos", "lin_vel", "ang_vel", "joint_vel")

    @property
    def active(self) -> bool:
        return any(getattr(self, g) > 0 for g in self.GROUPS)


class Pushes(Strict):
    interval: float = Field(
        3.0, gt=0, allow_inf_nan=False, description="s between two kicks (a multiple of control_dt)"
    )
    velocity: SpeedRange = Field(
        (0.0, 0.5),
        description="kick speed ~ U(lo, hi), m/s, added to the trunk's velocity in a uniform horizontal direction",
    )


class Randomization(Strict):
    """What each world draws at its reset (ranges ~ U(lo, hi)) and what perturbs it during the episode."""

    friction: FrictionRange | None = Field(
        None, description="floor-foot friction coefficient (robot.friction when off)"
    )
    trunk_mass_scale: PositiveRange | None = Field(
        None, description="trunk mass (and inertia) x scale: a payload of (scale - 1) * trunk mass"
    )
    trunk_com_offset: tuple[OffsetRange, OffsetRange, OffsetRange] | None = Field(
        None, description="shift of the trunk's centre of mass, per trunk axis x, y, z, m"
    )
    motor_strength: PositiveRange | None = Field(None, description="joint torque and its limit x scale")
    kp_scale: PositiveRange | None = Field(None, description="joint PD stiffness x scale")
    kd_scale: PositiveRange | None = Field(None, description="joint PD damping x scale")
    latency: LatencyRange = Field(
        (0, 0), description="physics steps by which the joint targets reach the PD late, ~ U{lo..hi}"
    )
    observation_noise: ObservationNoise = ObservationNoise()
    pushes: Pushes | None = Field(None, description="velocity kicks of the trunk every interval s")

    @property
    def samples_world(self) -> bool:
        """Whether a reset draws anything (the model fields or the PD's per-world factors)."""
        return any(
            getattr(self, f) is not None
            for f in ("friction", "trunk_mass_scale", "trunk_com_offset", "motor_strength", "kp_scale", "kd_scale")
        ) or self.latency != (0, 0)

    @property
    def active(self) -> bool:
        return self.samples_world or self.pushes is not None or self.observation_noise.active
