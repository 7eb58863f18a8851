"""The gait experiment spec: pydantic models that are the one source of truth.

Every default is the value the paper or its public code used (see the README's spec reference), so a
spec can be as short as a name and a gait. Cross-field rules (rates that divide, bands that tile the
command range, gaits that exist) are model validators, so an invalid spec never exists as an object.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from gaitspec.costs import Costs, Curriculum
from gaitspec.fields import (
    INT32_MAX,
    LEGS,
    MIN_SIM_DT,
    RATIO_TOL,
    Finite,
    Interval,
    NonNegative,
    Phase,
    Positive,
)
from gaitspec.learning import Policy, Ppo, RandomPeriod, Train
from gaitspec.randomization import Randomization
from gaitspec.strict import Strict


# --------------------------------------------------------------------------- robot
class JointTriple(Strict):
    """One value per joint kind of a leg, the same for all four legs."""

    hip: Finite
    thigh: Finite
    calf: Finite


class Robot(Strict):
    model: Literal["laikago"] = "laikago"
    dof: Literal[8, 12] = Field(8, description="8 = hips locked at the nominal angle (the paper); 12 = all joints")
    leg_order: tuple[Literal["FR"], Literal["FL"], Literal["RR"], Literal["RL"]] = LEGS
    nominal: JointTriple = JointTriple(hip=0.0, thigh=0.5, calf=-1.0)
    base_height: Positive = Field(0.46, description="trunk height of the nominal pose at reset, m")
    action_scale: Positive = Field(0.6, description="joint target = nominal + action_scale * action")
    # The paper's RaiSim code used Kp 40 / Kd 1; our MuJoCo Laikago cannot hold its nominal pose with
    # them (it sags and rolls over after 1.7 s, tests/test_robot.py), so the default is stiffer.
    kp: Positive = Field(100.0, description="joint PD stiffness, N·m/rad (paper's code: 40, too soft here)")
    kd: NonNegative = Field(2.0, description="joint PD damping, N·m·s/rad (paper's code: 1)")
    torque_limit: JointTriple = JointTriple(hip=20.0, thigh=55.0, calf=55.0)
    friction: Positive = 0.8

    @field_validator("torque_limit")
    @classmethod
    def _positive_torque(cls, v: JointTriple) -> JointTriple:
        for name in ("hip", "thigh", "calf"):
            if getattr(v, name) <= 0:
                raise ValueError(f"{name} torque limit must be positive")
        return v


# --------------------------------------------------------------------------- timing
class Timing(Strict):
    sim_dt: Positive = Field(0.0025, description="physics step, s")
    control_dt: Positive = Field(0.01, description="low-level (local feedback) policy step, s")
    cpg_dt: Positive = Field(0.05, description="high-level (CPG) policy step, s")
    episode_length: Positive = Field(4.0, description="episode timeout, s")
    command_resample: Positive = Field(2.0, description="period of the per-env command resampling, s")

    @staticmethod
    def ratio(num: float, den: float) -> int | None:
        """``num / den`` if it is an integer >= 1, else None."""
        r = num / den
        if not math.isfinite(r):  # e.g. 1e300 / 1e-300: round() would raise OverflowError
            return None
        k = round(r)
        return k if k >= 1 and abs(r - k) <= RATIO_TOL * max(1.0, r) else None

    @model_validator(mode="after")
    def _integer_rates(self) -> Timing:
        pairs = (
            ("control_dt", "sim_dt"),
            ("cpg_dt", "control_dt"),
            ("episode_length", "cpg_dt"),
            ("command_resample", "cpg_dt"),
        )
        if self.sim_dt < MIN_SIM_DT:
            raise ValueError(
                f"sim_dt ({self.sim_dt:g}) must be at least {MIN_SIM_DT:g} s: MuJoCo Warp's float32 "
                "time and state cannot resolve a smaller step"
            )
        for hi, lo in pairs:
            if self.ratio(getattr(self, hi), getattr(self, lo)) is None:
                raise ValueError(
                    f"{hi} ({getattr(self, hi)}) must be an integer multiple of {lo} ({getattr(self, lo)})"
                )
        # The kernels count physics and control steps in int32.
        counts = (
            ("control_dt / sim_dt", self.decimation),
            ("episode_length / control_dt", self.episode_steps),
            ("command_resample / control_dt", self.resample_steps),
            ("episode_length / sim_dt", self.episode_steps * self.decimation),
        )
        for what, n in counts:
            if n > INT32_MAX:
                raise ValueError(
                    f"{what} is {n:,} steps, more than the kernels' int32 step counters hold ({INT32_MAX:,})"
                )
        return self

    @property
    def decimation(self) -> int:
        """Physics steps per low-level step."""
        return self.ratio(self.control_dt, self.sim_dt)

    @property
    def cpg_decimation(self) -> int:
        """Low-level steps per high-level (CPG) step."""
        return self.ratio(self.cpg_dt, self.control_dt)

    @property
    def episode_steps(self) -> int:
        return self.ratio(self.episode_length, self.control_dt)

    @property
    def resample_steps(self) -> int:
        return self.ratio(self.command_resample, self.control_dt)


class Sim(Strict):
    """MuJoCo Warp's buffer sizes; None (the default) sizes them from the model (hgait_warp/sim/world.py)."""

    njmax: Annotated[int, Field(ge=1, le=1 << 16)] | None = Field(
        None,
        description="constraint rows per world, a strict per-world limit: a world that needs more is reset and "
        "counted as diverged (default: every robot geom on the floor at once)",
    )
    nconmax: Annotated[int, Field(ge=1, le=1 << 16)] | None = Field(
        None, description="contacts per world, pooled over all worlds (default 16)"
    )


# --------------------------------------------------------------------------- command, cpg, gaits
class Command(Strict):
    velocity: Interval = Field((0.1, 1.5), description="forward command velocity v ~ U(lo, hi), m/s")


class Cpg(Strict):
    period: Interval = Field((0.1, 1.0), description="bounds of the CPG period T the high level may choose, s")
    initial_period: Positive = Field(0.5, description="period at reset, and the high level's initial output, s")
    amplitude: Literal["relu", "abs", "softplus"] = Field(
        "relu", description="how the low level's raw amplitude output becomes A >= 0 (the paper's code: relu)"
    )
    initial_amplitude: NonNegative = Field(
        0.0,
        description="the low level's initial raw amplitude (its output bias), so that the thighs swing from the "
        "start (0: the paper's; its policies learn to hold A below 0, where relu hides the thigh from the noise)",
    )
    amplitude_std: Positive | None = Field(
        None,
        description="the initial exploration std of the low level's amplitude output (default: policy.low.init_std, "
        "as every other output); a small one leaves the policy no noise to escape by holding A below 0",
    )
    amplitude_min: NonNegative = Field(
        0.0,
        description="a floor on A after its transform (0: the paper's), so that the CPG keeps driving the thighs "
        "where the low level would let them die out and set the footfalls with the calves alone",
    )

    @model_validator(mode="after")
    def _positive_bounds(self) -> Cpg:
        lo, hi = self.period
        if lo <= 0:
            raise ValueError(f"period bounds must be positive, got lower bound {lo}")
        if not lo <= self.initial_period <= hi:
            raise ValueError(f"initial_period {self.initial_period} lies outside period bounds [{lo}, {hi}]")
        return self


class Gait(Strict):
    phase: tuple[Phase, Phase, Phase, Phase] = Field(
        description="CPG phase offset C_i per leg [FR, FL, RR, RL], radians or expressions like '0.5pi'"
    )
    description: str = ""


class Band(Strict):
    gait: str
    velocity: Interval = Field(description="command-velocity interval (lo, hi] in which this gait runs, m/s")


class Transition(Strict):
    mode: Literal["jump", "smooth"] = Field(
        "jump", description="jump: the paper's step change of phase at a band change; smooth: bounded phase rate"
    )
    duration: Positive = Field(0.5, description="smooth mode: time to move a phase offset by pi, s")


# --------------------------------------------------------------------------- the spec
class GaitSpec(Strict):
    """A whole gait experiment: robot, timing, gaits and their velocity bands, costs, learning."""

    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    controller: Literal["hierarchical", "end_to_end"] = "hierarchical"
    robot: Robot = Robot()
    timing: Timing = Timing()
    sim: Sim = Sim()
    command: Command = Command()
    cpg: Cpg = Cpg()
    gaits: dict[Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")], Gait] = Field(
        default_factory=dict, description="named phase vectors; an end_to_end controller needs none"
    )
    bands: list[Band] = Field(default_factory=list, description="the paper's f(v): which gait runs at which speed")
    transition: Transition = Transition()
    costs: Costs = Costs()
    curriculum: Curriculum = Curriculum()
    policy: Policy = Policy()
    ppo: Ppo = Ppo()
    ppo_high: dict[str, Any] = Field(
        default_factory=dict,
        description="the high level's PPO settings where they differ from 'ppo' (its field names), e.g. {gamma: 0.95}",
    )
    train: Train = Train()
    seed: Annotated[int, Field(ge=0, lt=2**31)] = 1
    randomization: Randomization = Field(
        default_factory=Randomization, description="domain randomisation and perturbations (all off: the paper's)"
    )

    @model_validator(mode="before")
    @classmethod
    def _default_single_band(cls, data: object) -> object:
        # A single-gait spec needs no bands: one band over the whole command range.
        if isinstance(data, dict) and "bands" not in data and isinstance(data.get("gaits"), dict):
            if len(data["gaits"]) == 1:
                command = data.get("command") or {}
                velocity = command.get("velocity", Command().velocity) if isinstance(command, dict) else None
                data = {**data, "bands": [{"gait": next(iter(data["gaits"])), "velocity": velocity}]}
        return data

    @model_validator(mode="after")
    def _bands_tile_command_range(self) -> GaitSpec:
        if self.controller == "hierarchical" and not self.gaits:
            raise ValueError("a hierarchical controller needs at least one gait in 'gaits'")
        if self.gaits and not self.bands:
            raise ValueError("several gaits need 'bands' saying which gait runs at which command velocity")
        problems = band_problems(self) if self.bands else []
        if problems:
            raise ValueError("; ".join(msg for _, msg in problems))
        for size in ("njmax", "nconmax"):  # MuJoCo Warp allocates num_envs times either, indexed in int32
            value = getattr(self.sim, size)
            if value is not None and value * self.train.num_envs > INT32_MAX:
                raise ValueError(
                    f"sim.{size} ({value}) × train.num_envs ({self.train.num_envs}) is more than the "
                    f"{INT32_MAX:,} entries MuJoCo Warp's int32 indices reach"
                )
        if self.train.rollout_steps % self.timing.cpg_decimation:
            raise ValueError(
                f"train.rollout_steps ({self.train.rollout_steps}) must be a multiple of the "
                f"CPG decimation cpg_dt/control_dt ({self.timing.cpg_decimation})"
            )
        return self

    @model_validator(mode="after")
    def _ppo_high_fits(self) -> GaitSpec:
        if self.ppo_high:
            if self.controller != "hierarchical":
                raise ValueError("ppo_high: an end_to_end controller has no high level to give settings to")
            self.high_ppo()  # raises, naming the field
        return self

    @model_validator(mode="after")
    def _pushes_on_control_steps(self) -> GaitSpec:
        pushes = self.randomization.pushes
        if pushes is not None and Timing.ratio(pushes.interval, self.timing.control_dt) is None:
            raise ValueError(
                f"randomization.pushes.interval ({pushes.interval}) must be an integer multiple of "
                f"timing.control_dt ({self.timing.control_dt})"
            )
        return self

    @model_validator(mode="after")
    def _cpg_options_fit(self) -> GaitSpec:
        draw = self.train.random_period
        if self.controller != "hierarchical":
            if self.cpg.initial_amplitude != 0.0:
                raise ValueError("cpg.initial_amplitude: an end_to_end controller has no CPG amplitude")
            if self.cpg.amplitude_std is not None:
                raise ValueError("cpg.amplitude_std: an end_to_end controller has no CPG amplitude")
            if draw.fraction != 0.0:
                raise ValueError("train.random_period: an end_to_end controller has no CPG period to draw")
            if self.policy.low_observes_command:
                raise ValueError(
                    "policy.low_observes_command: an end_to_end controller's one policy observes the command already"
                )
        amplitude_std, low = self.cpg.amplitude_std, self.policy.low
        for name in ("min_std", "initial_min_std"):
            floor = getattr(low, name)
            if amplitude_std is not None and floor is not None and amplitude_std < floor:
                raise ValueError(f"cpg.amplitude_std ({amplitude_std}) lies below policy.low.{name} ({floor})")
        if draw.fraction == 0.0:
            return self
        lo, hi = self.cpg.period
        if draw.period is not None and not lo <= draw.period[0] <= draw.period[1] <= hi:
            raise ValueError(f"train.random_period.period {list(draw.period)} must lie within cpg.period [{lo}, {hi}]")
        return self

    def high_ppo(self) -> Ppo:
        """The high level's PPO settings: ``ppo`` with ``ppo_high`` laid over it."""
        try:
            return Ppo.model_validate({**self.ppo.model_dump(), **self.ppo_high})
        except ValidationError as exc:
            raise ValueError(error_summary(exc, prefix="ppo_high")) from None

    # ------------------------------------------------------------------ derived views
    @property
    def gait_names(self) -> list[str]:
        """Gaits in band order: index k is the gait of the one-hot code's k-th entry."""
        names: list[str] = []
        for band in self.bands:
            if band.gait not in names:
                names.append(band.gait)
        return names

    @property
    def band_edges(self) -> list[float]:
        """Upper edges of the bands, sorted; band k holds lo_k < v <= edge_k."""
        return [b.velocity[1] for b in self.sorted_bands]

    @property
    def sorted_bands(self) -> list[Band]:
        return sorted(self.bands, key=lambda b: b.velocity[0])

    def hash(self) -> str:
        """SHA-256 of the canonical JSON of the resolved spec (its provenance id)."""
        return _sha256(self.model_dump(mode="json", exclude=self._unset_since_v1()))

    def compat_hash(self) -> str:
        """The experiment without its training budget: a checkpoint resumes under any spec with this
        hash (more iterations, another env count)."""
        return _sha256(self.model_dump(mode="json", exclude={**self._unset_since_v1(), "train": True}))

    def _unset_since_v1(self) -> dict:
        # Fields added after specs were first hashed stay out of the hash while at their defaults, so a
        # spec keeps the hash that its runs' provenance records.
        exclude: dict = {} if self.ppo_high else {"ppo_high": True}
        held = {level: _at_v1(getattr(self.policy, level)) for level in ("low", "high")}
        policy: dict = {level: names for level, names in held.items() if names}
        policy.update({name: True for name in _at_v1(self.policy)})
        if policy:
            exclude["policy"] = policy
        ppo = _at_v1(self.ppo)
        if ppo:
            exclude["ppo"] = ppo
        unset_costs = {
            name
            for name, old in (("linear_velocity_error", "full"), ("joint_speed_norm", "squared"), ("torque_norm", "l2"))
            if getattr(self.costs, name) == old
        }
        costs: dict = {name: True for name in unset_costs}
        for name in Costs.TERMS:
            if held := _at_v1(getattr(self.costs, name)):
                costs[name] = held
        if costs:
            exclude["costs"] = costs
        if self.curriculum.schedule == "iteration" and self.curriculum.k_c_final == 0.97:
            exclude["curriculum"] = {"schedule", "k_c_final"}
        if not self.randomization.active:
            exclude["randomization"] = True
        if self.sim == Sim():
            exclude["sim"] = True
        for section in ("train", "cpg"):
            held = _at_v1(getattr(self, section))
            if held:
                exclude[section] = held
        return exclude


# Fields added after specs were first hashed, with the value that reproduces what a spec trained before
# they existed (their behaviour then). Not necessarily today's default: a default may change, and a spec
# that trains differently must hash differently.
V1_VALUES: dict[str, dict[str, object]] = {
    "Policy": {"low_observes_command": False},
    "PolicyNet": {
        "noise_hold": 1,
        "std_type": "softplus",
        "init": "orthogonal",
        "monotone": "none",
        "initial_min_std": None,
        "min_std_from": 0.0,
        "min_std_until": 1.0,
    },
    "Cpg": {"initial_amplitude": 0.0, "amplitude_std": None, "amplitude_min": 0.0},
    "Train": {"random_period": RandomPeriod(), "matmul_precision": "highest"},
    "Term": {"initial_weight": None},
    "Ppo": {
        "bounds_loss_coef": 0.0,
        "normalizer_update": "act",
        "grad_clip": "global",
        "shuffle": "epoch",
        "advantage_norm": "minibatch",
    },
}


def _at_v1(model: BaseModel) -> set[str]:
    """The fields of ``model`` added since v1 that hold their v1 value (``V1_VALUES``, by its class or a base)."""
    added = next(V1_VALUES[c.__name__] for c in type(model).__mro__ if c.__name__ in V1_VALUES)
    return {name for name, value in added.items() if getattr(model, name) == value}


def error_summary(exc: ValidationError, prefix: str = "") -> str:
    """pydantic's errors on one line, each as ``field.path: message`` (under ``prefix``; ``spec`` for the whole),
    without pydantic's 'Value error, ' tag on a validator's own message."""
    return "; ".join(
        f"{'.'.join(str(p) for p in ((prefix,) if prefix else ()) + tuple(e['loc'])) or 'spec'}: "
        f"{e['msg'].removeprefix('Value error, ')}"
        for e in exc.errors()
    )


def _sha256(data: dict) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def band_problems(spec: GaitSpec) -> list[tuple[tuple, str]]:
    """(field path, message) for every band that overlaps, leaves a gap, leaves the range or names no gait."""
    problems: list[tuple[tuple, str]] = []
    for i, band in enumerate(spec.bands):
        if band.gait not in spec.gaits:
            known = ", ".join(sorted(spec.gaits))
            problems.append((("bands", i, "gait"), f"band names undefined gait {band.gait!r} (defined: {known})"))
    lo_cmd, hi_cmd = spec.command.velocity
    order = sorted(range(len(spec.bands)), key=lambda i: spec.bands[i].velocity[0])
    tol = 1e-9
    first, last = spec.bands[order[0]], spec.bands[order[-1]]
    if abs(first.velocity[0] - lo_cmd) > tol:
        problems.append(
            (("bands", order[0], "velocity"), f"lowest band starts at {first.velocity[0]}, command range at {lo_cmd}")
        )
    if abs(last.velocity[1] - hi_cmd) > tol:
        problems.append(
            (("bands", order[-1], "velocity"), f"highest band ends at {last.velocity[1]}, command range at {hi_cmd}")
        )
    for a, b in zip(order, order[1:]):
        hi_a, lo_b = spec.bands[a].velocity[1], spec.bands[b].velocity[0]
        if lo_b < hi_a - tol:
            problems.append((("bands", b, "velocity"), f"band overlaps band {a} on ({lo_b}, {hi_a}]"))
        elif lo_b > hi_a + tol:
            problems.append((("bands", b, "velocity"), f"gap between bands {a} and {b}: ({hi_a}, {lo_b}]"))
    return problems
