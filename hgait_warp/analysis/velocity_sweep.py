"""The velocity sweep of an evaluation: its command (0.3 m/s held 1 s, a ramp, 1.5 m/s held 1 s), its trace in
the eval result, and its tracking error, whole and split at the gait changes. Pure NumPy, as ``metrics``."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hgait_warp.analysis.eval_result import numbers
from hgait_warp.analysis.metrics import nanmean

SWEEP = (0.3, 1.5)  # m/s: the eval's sweep holds 1 s at 0.3, ramps, and holds 1 s at 1.5


def sweep_profile(seconds: float, lo: float = SWEEP[0], hi: float = SWEEP[1]):
    """The sweep's command at time t (s): ``lo`` for 1 s, a linear ramp to ``hi`` over ``seconds - 2`` s,
    then ``hi`` (a sweep of 2 s or less steps from ``lo`` to ``hi`` at 1 s)."""
    span = max(seconds - 2.0, 1e-9)
    return lambda t: float(np.clip(lo + (hi - lo) * (t - 1.0) / span, lo, hi))


def sweep_tracking_error(command: Any, velocity: Any, alive: Any = None, warmup_steps: int = 0) -> float:
    """Tracking error through a velocity sweep, m/s: mean |v − v_cmd| over all (alive) steps
    from ``warmup_steps`` on, pooled over envs when the arrays are (T, N)."""
    command = np.asarray(command, float)
    velocity = np.asarray(velocity, float)
    mask = np.ones(command.shape, bool) if alive is None else np.asarray(alive, bool).copy()
    mask[: max(int(warmup_steps), 0)] = False
    err = np.abs(velocity - command)[mask]
    return float(err.mean()) if err.size else math.nan


CHANGE_WINDOW = 0.75  # s either side of a gait change: the part of a sweep that a transition can disturb
SWEEP_START = 1.0  # s: the sweep's first hold, which starts from rest


def sweep_at_changes(sweep: Mapping[str, Any], window: float = CHANGE_WINDOW) -> dict[str, float]:
    """A sweep trace's tracking error in three parts, over the trace's mean velocity and alive steps: its first
    ``SWEEP_START`` s (``from_rest``: the start from standing), the steps within ``window`` s of a gait change
    after that (``at_changes``, NaN where the gait never changes) and the rest (``between_changes``): what the
    transitions cost beyond walking the ramp."""
    time, command, velocity = (numbers(sweep[key]) for key in ("time", "command", "velocity"))
    gait = np.asarray([-1 if g is None else g for g in sweep.get("gait") or [-1] * len(time)], int)
    alive = np.asarray(sweep.get("alive") or [True] * len(time), bool) & np.isfinite(velocity)
    start = time < SWEEP_START
    near = np.zeros(len(time), bool)
    changes = np.flatnonzero(np.diff(gait) != 0) + 1
    for i in changes:
        near |= np.abs(time - time[i]) <= window
    near &= ~start
    rest = ~near & ~start

    def part(mask: np.ndarray) -> float:
        return sweep_tracking_error(command[mask], velocity[mask], alive[mask]) if mask.any() else math.nan

    return {"from_rest": part(start), "at_changes": part(near), "between_changes": part(rest), "changes": len(changes)}


def sweep_trace(
    traj: Mapping[str, Any], env: int | None = None, gait_names: Sequence[str] | None = None
) -> dict[str, Any]:
    """The ``sweep`` entry of an eval result from a ramp trajectory: {time, command, velocity,
    period, gait, alive, tracking_error}, one env's (``env``) or the mean over alive envs."""
    command = np.asarray(traj["command"], float)
    velocity = np.asarray(traj["velocity"], float)
    alive = np.asarray(traj["alive"], bool)
    T = command.shape[0]
    period = np.asarray(traj["period"], float) if "period" in traj else np.full(command.shape, np.nan)
    gait = np.asarray(traj["gait"], int) if "gait" in traj else np.full(command.shape, -1)
    if env is not None:
        sel = [env]
    else:
        sel = list(range(command.shape[1]))
    a = alive[:, sel]
    with np.errstate(invalid="ignore"):
        vel = nanmean(np.where(a, velocity[:, sel], np.nan), axis=1)
        per = nanmean(np.where(a, period[:, sel], np.nan), axis=1)
    out = {
        "time": (np.arange(T) * float(traj["dt"])).tolist(),
        "command": command[:, sel].mean(axis=1),
        "velocity": vel,
        "period": per,
        "gait": gait[:, sel[0]],
        "alive": a.any(axis=1),
        "tracking_error": sweep_tracking_error(command[:, sel], velocity[:, sel], a),
    }
    if gait_names is not None:
        out["gait_names"] = list(gait_names)
    return out
