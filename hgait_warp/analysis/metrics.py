"""Evaluation metrics over a recorded trajectory: pure NumPy, no Warp, MuJoCo or torch.

A **trajectory** is a dict of arrays, time first (``T`` control steps, ``N`` envs):

==========  ==========  ===================================================================
key         shape       meaning
==========  ==========  ===================================================================
command     (T, N)      command velocity, m/s (fixed per env during a fixed-command eval)
velocity    (T, N)      forward base velocity (world x), m/s
power       (T, N)      mechanical power Σ_j |τ_j·q̇_j|, W, averaged over the control step
period      (T, N)      CPG period the high level chose, s (NaN for an end-to-end controller)
gait        (T, N)      int gait code (index into the spec's gait names; optional)
contact     (T, N, 4)   bool foot contact, legs [FR, FL, RR, RL]
alive       (T, N)      bool; False from the step the env fell on (fallen envs are not reset)
dt          scalar      control step, s
mass        scalar      robot mass, kg
gravity     scalar      9.81 m/s² (optional, default 9.81)
==========  ==========  ===================================================================

The **valid** steps of an env are its alive steps at or after ``warmup_steps``; every mean below is
over valid steps only, so an env that fell counts up to its fall (and in the fall rate).

Gait fidelity compares each leg's measured touchdown phase relative to FR with the phase the
spec's phase vector implies. Leg i's CPG angle is θ_i = B·t + ψ + C_i (docs/equations.md); stance
begins when θ_i passes a fixed value θ* (the CPG signal starts rising), i.e. at
t_i = (θ* − ψ − C_i)/B, so leg i touches down (C_FR − C_i)/B after FR: a lag of
(C_FR − C_i)/(2π) cycles. Trot [π, 0, 0, π] → [0, 0.5, 0.5, 0]; pace [π, 0, π, 0] →
[0, 0.5, 0, 0.5]; bound [π, π, 0, 0] → [0, 0, 0.5, 0.5].

:func:`summarize_by_command` gives the per-command summaries and :func:`speed_power_pairs` the
per-env points of the energy plot; :func:`summary_to_jsonable` makes either JSON-safe (NaN → None).
``hgait_warp/analysis/report.py`` documents the eval-result JSON built from them.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hgait_warp.analysis.footfalls import (
    Footfall,
    debounce_contact,
    duty_factor,
    expected_footfall_phases,
    fidelity_error,
    footfall_from_samples,
    footfall_samples,
)

LEGS = ("FR", "FL", "RR", "RL")
NUM_LEGS = 4
PAPER_COMMANDS = (0.3, 0.6, 0.9, 1.2, 1.5)
ENERGY_BIN_CENTERS = (0.1, 0.3, 0.5, 0.7, 0.9, 1.1, 1.3, 1.5)
ENERGY_BIN_WIDTH = 0.2
FIDELITY_TARGET = 0.05  # cycles: issue 17's bar, every leg's touchdown within 0.05 cycle of its spec's
GRAVITY = 9.81
DEBOUNCE_STEPS = 2  # the eval's: a contact run shorter than 2 control steps is a flicker, not a step


# --------------------------------------------------------------------------------------------
# small helpers


def nanmean(x: Any, axis: int | None = None) -> Any:
    """Mean ignoring NaN; NaN (not a warning) where everything is NaN or empty."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return np.nan if axis is None else np.full(np.delete(x.shape, axis), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(x, axis=axis)


def _nanstd(x: Any) -> float:
    """Population standard deviation ignoring NaN; NaN when nothing is left."""
    x = np.asarray(x, dtype=float)
    x = x[~np.isnan(x)]
    return float(np.std(x)) if x.size else math.nan


def _masked_mean(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per env (axis 1) mean of ``values`` over the steps where ``mask``; NaN for no step."""
    values = np.asarray(values, dtype=float)
    count = mask.sum(axis=0)
    total = np.where(mask, values, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def valid_mask(traj: Mapping[str, Any], warmup_steps: int = 0) -> np.ndarray:
    """(T, N) bool: ``alive[t, n] and t >= warmup_steps``."""
    alive = np.asarray(traj["alive"], dtype=bool)
    mask = alive.copy()
    mask[: max(int(warmup_steps), 0)] = False
    return mask


# --------------------------------------------------------------------------------------------
# tracking, speed, power, cost of transport, falls


def tracking_error(traj: Mapping[str, Any], warmup_steps: int = 0) -> np.ndarray:
    """Per env mean velocity tracking error, m/s: e_n = mean_{t valid} |v[t, n] − v_cmd[t, n]|.

    Returns shape (N,); NaN for an env with no valid step (it fell before ``warmup_steps``)."""
    err = np.abs(np.asarray(traj["velocity"], float) - np.asarray(traj["command"], float))
    return _masked_mean(err, valid_mask(traj, warmup_steps))


def mean_speed(traj: Mapping[str, Any], warmup_steps: int = 0) -> np.ndarray:
    """Per env mean measured forward speed, m/s: mean_{t valid} v[t, n]. Shape (N,)."""
    return _masked_mean(traj["velocity"], valid_mask(traj, warmup_steps))


def mean_power(traj: Mapping[str, Any], warmup_steps: int = 0) -> np.ndarray:
    """Per env mean mechanical power, W: mean_{t valid} Σ_j |τ_j·q̇_j|. Shape (N,)."""
    return _masked_mean(traj["power"], valid_mask(traj, warmup_steps))


def mean_period(traj: Mapping[str, Any], warmup_steps: int = 0) -> np.ndarray:
    """Per env mean CPG period, s, over valid steps (NaN for an end-to-end controller)."""
    if "period" not in traj:
        return np.full(np.asarray(traj["alive"]).shape[1], np.nan)
    period = np.asarray(traj["period"], float)
    mask = valid_mask(traj, warmup_steps) & ~np.isnan(period)
    return _masked_mean(period, mask)


PERIOD_LIMIT_TOL = 0.005  # s: a mean CPG period this close to an end of the CPG's range sits at its clamp


def commands_at_period_limit(
    per_command: Sequence[Mapping[str, Any]], period_range: Sequence[float], tol: float = PERIOD_LIMIT_TOL
) -> list[float]:
    """The commands at which the mean CPG period sits at an end of the CPG's range: there the high level no
    longer chooses a period, and the low level sets the speed alone (results/experiments.md, item quiet-s)."""
    lo, hi = (float(x) for x in period_range)
    out = []
    for row in per_command:
        period = row.get("period")
        if period is not None and np.isfinite(period) and min(period - lo, hi - period) <= tol:
            out.append(float(row["command"]))
    return out


def cost_of_transport(power: Any, speed: Any, mass: float, gravity: float = GRAVITY) -> Any:
    """Dimensionless cost of transport COT = P / (m·g·v), with v the measured speed.

    NaN where v <= 1e-6 (an env that does not move forward has no finite COT)."""
    power = np.asarray(power, float)
    speed = np.asarray(speed, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        cot = np.where(speed > 1e-6, power / (float(mass) * float(gravity) * speed), np.nan)
    return float(cot) if cot.ndim == 0 else cot


def fell(alive: Any) -> np.ndarray:
    """Per env: True when the env fell at some step, i.e. ``alive`` is False anywhere. Shape (N,)."""
    return ~np.asarray(alive, dtype=bool).all(axis=0)


def fall_rate(alive: Any) -> float:
    """Fraction of envs that fell: (number of envs with any ``alive`` False) / N."""
    f = fell(alive)
    return float(f.mean()) if f.size else math.nan


# --------------------------------------------------------------------------------------------
# energy by measured speed (the paper's binning)


def energy_by_speed_bins(
    speeds: Any,
    powers: Any,
    centers: Sequence[float] = ENERGY_BIN_CENTERS,
    width: float = ENERGY_BIN_WIDTH,
    cots: Any = None,
    mass: float | None = None,
    gravity: float = GRAVITY,
) -> dict[str, np.ndarray]:
    """The paper's energy plot: samples binned by measured speed into bins [c − w/2, c + w/2)
    centred on ``centers`` (0.1, 0.3, …, 1.5 m/s, width 0.2), then per bin the mean power (W).

    Per bin also the COT: the mean of the samples' ``cots`` when given, else
    P̄_bin / (m·g·v̄_bin) when ``mass`` is given, else NaN. Every value is NaN where a bin is
    empty. Returns arrays keyed ``center, count, speed, power, power_std, cot``."""
    speeds = np.asarray(speeds, float).ravel()
    powers = np.asarray(powers, float).ravel()
    if speeds.shape != powers.shape:
        raise ValueError(f"speeds {speeds.shape} and powers {powers.shape} differ in shape")
    cot_samples = None if cots is None else np.asarray(cots, float).ravel()
    centers = np.asarray(centers, float)
    n = centers.size
    out = {
        "center": centers,
        "count": np.zeros(n, int),
        "speed": np.full(n, np.nan),
        "power": np.full(n, np.nan),
        "power_std": np.full(n, np.nan),
        "cot": np.full(n, np.nan),
    }
    finite = np.isfinite(speeds) & np.isfinite(powers)
    for b, c in enumerate(centers):
        sel = finite & (speeds >= c - width / 2) & (speeds < c + width / 2)
        k = int(sel.sum())
        out["count"][b] = k
        if k == 0:
            continue
        out["speed"][b] = speeds[sel].mean()
        out["power"][b] = powers[sel].mean()
        out["power_std"][b] = powers[sel].std()
        if cot_samples is not None:
            out["cot"][b] = nanmean(cot_samples[sel])
        elif mass is not None:
            out["cot"][b] = cost_of_transport(out["power"][b], out["speed"][b], mass, gravity)
    return out


# --------------------------------------------------------------------------------------------
# the per-command summary and the per-env points (what `hgait eval` writes)


def _phase_vector_for(phase_vectors: Any, code: int) -> Sequence[float] | None:
    if phase_vectors is None or code < 0:
        return None
    if isinstance(phase_vectors, Mapping):
        values = list(phase_vectors.values())
        if code in phase_vectors:
            return phase_vectors[code]
        # a {gait name: phase} mapping in code order
        return values[code] if all(isinstance(k, str) for k in phase_vectors) and code < len(values) else None
    seq = list(phase_vectors)
    return seq[code] if code < len(seq) else None


def _gait_name_for(gait_names: Any, phase_vectors: Any, code: int) -> str | None:
    if code < 0:
        return None
    if gait_names is not None and code < len(gait_names):
        return str(gait_names[code])
    if isinstance(phase_vectors, Mapping) and all(isinstance(k, str) for k in phase_vectors):
        names = list(phase_vectors)
        return names[code] if code < len(names) else None
    return None


def _valid_segment(alive_col: np.ndarray, warmup_steps: int) -> slice:
    """Contiguous valid steps of one env: from warmup up to (not including) its first dead step."""
    start = max(int(warmup_steps), 0)
    dead = np.flatnonzero(~alive_col[start:])
    end = start + int(dead[0]) if dead.size else alive_col.shape[0]
    return slice(start, end)


def summarize_by_command(
    traj: Mapping[str, Any],
    warmup_steps: int = 0,
    phase_vectors: Mapping[Any, Sequence[float]] | Sequence[Sequence[float]] | None = None,
    gait_names: Sequence[str] | None = None,
    debounce_steps: int = DEBOUNCE_STEPS,
) -> list[dict[str, Any]]:
    """One summary per distinct command value, ascending; envs are grouped by their command at
    step 0 (rounded to 1e-6 m/s). ``phase_vectors`` maps a gait code to its phase vector
    (radians) — a list in code order, a {code: phase} or a {gait name: phase} dict in code order
    (a spec's gaits); without it (an end-to-end controller) the expected pattern and fidelity are
    None. Each summary (NaN where undefined; :func:`summary_to_jsonable` turns NaN into None):

    - ``command`` m/s, ``num_envs``
    - ``tracking_error`` / ``tracking_error_std``: mean / std over envs of :func:`tracking_error`
    - ``speed`` (m/s), ``power`` (W), ``period`` (s): means over the group's valid steps per env,
      then over envs
    - ``cot`` = power / (mass·g·speed) from the group means (:func:`cost_of_transport`)
    - ``fall_rate``: fraction of the group's envs that fell (any step, warmup included)
    - ``duty_factor`` (4,): per leg fraction of valid steps in contact, envs pooled
    - ``gait``: name (or code as a string) of the gait most valid steps ran; ``gait_code``
    - ``footfall_phase`` / ``footfall_spread`` (4,): :func:`footfall_phases` with the FR cycles
      of every env of the group pooled (each env's valid segment, debounced by
      ``debounce_steps``); ``footfall_cycles`` the number of cycles; ``stride_period`` (s) the
      measured mean FR cycle
    - ``expected_footfall_phase`` (4,) from the gait's phase vector, ``fidelity_error`` (4,) per
      leg circular distance in cycles, ``fidelity_error_max`` the max over legs
    """
    alive = np.asarray(traj["alive"], bool)
    command = np.asarray(traj["command"], float)
    contact = np.asarray(traj["contact"], bool)
    dt = float(traj["dt"])
    mass = float(traj["mass"])
    gravity = float(traj.get("gravity", GRAVITY))
    gait = np.asarray(traj["gait"], int) if "gait" in traj else np.zeros(alive.shape, int)
    T, N = alive.shape
    if command.shape != (T, N) or contact.shape != (T, N, NUM_LEGS):
        raise ValueError(f"command {command.shape} / contact {contact.shape} do not match alive {(T, N)}")

    mask = valid_mask(traj, warmup_steps)
    err = tracking_error(traj, warmup_steps)
    speed = mean_speed(traj, warmup_steps)
    power = mean_power(traj, warmup_steps)
    period = mean_period(traj, warmup_steps)
    fallen = fell(alive)
    keys = np.round(command[0], 6)

    summaries = []
    for value in np.unique(keys):
        envs = np.flatnonzero(keys == value)
        group_speed = float(nanmean(speed[envs]))
        group_power = float(nanmean(power[envs]))

        codes = gait[:, envs][mask[:, envs]]
        codes = codes[codes >= 0]
        code = int(np.bincount(codes).argmax()) if codes.size else -1

        samples: list[list[np.ndarray]] = [[] for _ in range(NUM_LEGS)]
        cycles: list[np.ndarray] = []
        for n in envs:
            seg = _valid_segment(alive[:, n], warmup_steps)
            c = debounce_contact(contact[seg, n], debounce_steps)
            s, cyc = footfall_samples(c)
            for leg in range(NUM_LEGS):
                samples[leg].append(s[leg])
            cycles.append(cyc)
        foot = footfall_from_samples(
            [np.concatenate(s) if s else np.zeros(0) for s in samples],
            np.concatenate(cycles) if cycles else np.zeros(0),
            dt,
        )

        pv = _phase_vector_for(phase_vectors, code)
        if pv is not None:
            expected = expected_footfall_phases(pv)
            fid = fidelity_error(foot.phase, expected)
            fid_max = float(np.max(fid)) if not np.isnan(fid).any() else math.nan
        else:
            expected = fid = None
            fid_max = None
        name = _gait_name_for(gait_names, phase_vectors, code)

        summaries.append(
            {
                "command": float(value),
                "num_envs": int(envs.size),
                "tracking_error": float(nanmean(err[envs])),
                "tracking_error_std": _nanstd(err[envs]),
                "speed": group_speed,
                "power": group_power,
                "cot": cost_of_transport(group_power, group_speed, mass, gravity),
                "period": float(nanmean(period[envs])),
                "fall_rate": float(fallen[envs].mean()),
                "duty_factor": duty_factor(contact[:, envs], mask[:, envs]),
                "gait": name if name is not None else (str(code) if code >= 0 else None),
                "gait_code": code,
                "footfall_phase": foot.phase,
                "footfall_spread": foot.spread,
                "footfall_cycles": foot.cycles,
                "stride_period": foot.stride_period,
                "expected_footfall_phase": expected,
                "fidelity_error": fid,
                "fidelity_error_max": fid_max,
            }
        )
    return summaries


def summarize_spec_by_command(
    traj: Mapping[str, Any], warmup_steps: int, spec: Any, debounce_steps: int = DEBOUNCE_STEPS
) -> list[dict[str, Any]]:
    """:func:`summarize_by_command` with a spec's gaits (a ``gaitspec.GaitSpec``): their phase vectors and
    names, none for an end-to-end spec."""
    return summarize_by_command(
        traj,
        warmup_steps,
        phase_vectors=spec_phase_vectors(spec),
        gait_names=spec.gait_names or None,
        debounce_steps=debounce_steps,
    )


def spec_phase_vectors(spec: Any) -> dict[str, list[float]] | None:
    """{gait name: phase vector (radians)} of a spec's gaits in code order; None for an end-to-end spec."""
    return {name: list(spec.gaits[name].phase) for name in spec.gait_names} or None


def speed_power_pairs(
    traj: Mapping[str, Any], warmup_steps: int = 0, include_fallen: bool = False
) -> list[dict[str, float]]:
    """Per env points for the energy plot: {command, speed, power, cot} with the env's mean
    speed (m/s), mean power (W) and COT = power/(m·g·speed) over its valid steps. Envs that fell
    are left out unless ``include_fallen``; envs with no valid step always are."""
    speed = mean_speed(traj, warmup_steps)
    power = mean_power(traj, warmup_steps)
    cot = cost_of_transport(power, speed, float(traj["mass"]), float(traj.get("gravity", GRAVITY)))
    cot = np.atleast_1d(cot)
    command = np.asarray(traj["command"], float)[0]
    fallen = fell(traj["alive"])
    out = []
    for n in range(speed.shape[0]):
        if np.isnan(speed[n]) or (fallen[n] and not include_fallen):
            continue
        out.append(
            {"command": float(command[n]), "speed": float(speed[n]), "power": float(power[n]), "cot": float(cot[n])}
        )
    return out


def contact_trace(traj: Mapping[str, Any], env: int = 0, start: int = 0, steps: int | None = None) -> dict[str, Any]:
    """A ``contacts`` entry of an eval result: {dt, contact: steps × 4 list of 0/1} of one env from
    ``start`` (stopping before the env fell)."""
    alive = np.asarray(traj["alive"], bool)[:, env]
    seg = _valid_segment(alive, start)
    stop = seg.stop if steps is None else min(seg.stop, start + int(steps))
    c = np.asarray(traj["contact"], bool)[start:stop, env]
    return {"dt": float(traj["dt"]), "contact": c.astype(int).tolist()}


# --------------------------------------------------------------------------------------------
# JSON


def summary_to_jsonable(obj: Any) -> Any:
    """Recursively make ``obj`` JSON-safe: NumPy arrays → lists, NumPy scalars → Python numbers,
    NaN/±inf → None, dataclasses → dicts, tuples → lists."""
    if isinstance(obj, Footfall):
        obj = {"phase": obj.phase, "spread": obj.spread, "cycles": obj.cycles, "stride_period": obj.stride_period}
    if isinstance(obj, Mapping):
        return {str(k): summary_to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return summary_to_jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [summary_to_jsonable(v) for v in obj]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def from_jsonable(value: Any) -> Any:
    """A JSON number, (nested) list or None as a float / float array with None → NaN (the inverse
    of :func:`summary_to_jsonable` for numeric fields)."""
    arr = np.array(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr
