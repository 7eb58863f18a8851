"""Foot contacts of a trajectory: duty factor, touchdowns, the footfall pattern and its fidelity to the
spec's phase vector (pure NumPy; ``metrics`` documents the trajectory and the fidelity measure)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


def duty_factor(contact: Any, mask: Any = None) -> np.ndarray:
    """Per leg fraction of steps in contact: Σ_t g[t, i] / (number of steps).

    ``contact`` is (T, 4) or (T, N, 4); with a (T,) or (T, N) ``mask`` only those steps count (and
    for (T, N, 4) all envs are pooled). Returns shape (4,); NaN when no step counts."""
    contact = np.asarray(contact, dtype=bool)
    if mask is None:
        mask = np.ones(contact.shape[:-1], bool)
    mask = np.asarray(mask, bool)
    sel = contact[mask]  # (K, 4)
    if sel.shape[0] == 0:
        return np.full(contact.shape[-1], np.nan)
    return sel.mean(axis=0)


def debounce_contact(contact: Any, min_steps: int = 1) -> np.ndarray:
    """``contact`` (T, L) with every run of equal values shorter than ``min_steps`` steps, other
    than the first and the last, merged into the run before it (a one-step flicker of the contact
    sensor is not a step). ``min_steps <= 1`` returns a copy unchanged."""
    out = np.array(contact, dtype=bool, copy=True)
    squeeze = out.ndim == 1
    if squeeze:
        out = out[:, None]
    if min_steps > 1 and out.shape[0] > 2:
        for leg in range(out.shape[1]):
            col = out[:, leg]
            starts = np.concatenate(([0], np.flatnonzero(col[1:] != col[:-1]) + 1))
            if starts.size < 3:
                continue
            ends = np.append(starts[1:], col.shape[0])
            value = bool(col[0])  # value of the run being built
            for k in range(1, starts.size):
                s, e = starts[k], ends[k]
                if e - s < min_steps and k < starts.size - 1:
                    col[s:e] = value  # short inner run: absorbed by the run before it
                else:
                    value = bool(col[s])
    return out[:, 0] if squeeze else out


def touchdowns(contact: Any) -> list[np.ndarray]:
    """Touchdown step indices per leg: the t with contact[t − 1] False and contact[t] True.

    ``contact`` is (T, L) (or (T,), giving one leg); returns L int arrays, ascending. Step 0 is never
    a touchdown (its previous state is unknown)."""
    c = np.asarray(contact, dtype=bool)
    if c.ndim == 1:
        c = c[:, None]
    rising = ~c[:-1] & c[1:]
    return [np.flatnonzero(rising[:, leg]) + 1 for leg in range(c.shape[1])]


def circular_mean(phases: Any) -> float:
    """Circular mean of phases in cycles: atan2(Σ sin 2πφ, Σ cos 2πφ)/(2π) mod 1; NaN if empty."""
    a = 2 * np.pi * np.asarray(phases, float).ravel()
    if a.size == 0:
        return math.nan
    m = (math.atan2(np.sin(a).mean(), np.cos(a).mean()) / (2 * math.pi)) % 1.0
    return 0.0 if m > 1.0 - 1e-9 else m  # −1e-17 rounds to 1.0 - ε; report it as 0


def circular_spread(phases: Any) -> float:
    """Circular standard deviation in cycles: sqrt(−2 ln R)/(2π), R = |mean of e^{i2πφ}|.

    0 for identical phases, about 0.16 cycles for uniformly random ones over few samples (grows
    without bound as R → 0); NaN if empty."""
    a = 2 * np.pi * np.asarray(phases, float).ravel()
    if a.size == 0:
        return math.nan
    r = math.hypot(np.sin(a).mean(), np.cos(a).mean())
    r = min(max(r, 1e-12), 1.0)
    return math.sqrt(max(0.0, -2.0 * math.log(r))) / (2 * math.pi)


def footfall_samples(contact: Any) -> tuple[list[np.ndarray], np.ndarray]:
    """Raw footfall phases relative to FR, one sample per (FR cycle, touchdown of leg i in it).

    An FR cycle is [t_k, t_{k+1}) between consecutive FR touchdowns; leg i's touchdown at t in it
    has phase (t − t_k)/(t_{k+1} − t_k) ∈ [0, 1). Returns (per-leg sample arrays, FR cycle lengths
    in steps). FR's own samples are all 0."""
    tds = touchdowns(contact)
    fr = tds[0]
    cycles = np.diff(fr)
    samples: list[np.ndarray] = []
    for leg_tds in tds:
        if fr.size < 2:
            samples.append(np.zeros(0))
            continue
        k = np.searchsorted(fr, leg_tds, side="right") - 1  # cycle index of each touchdown
        ok = (k >= 0) & (k < fr.size - 1)
        k = k[ok]
        samples.append((leg_tds[ok] - fr[k]) / (fr[k + 1] - fr[k]))
    return samples, cycles


@dataclass(frozen=True)
class Footfall:
    """Measured footfall pattern of one contact trace (or of pooled traces)."""

    phase: np.ndarray  # (4,) circular mean touchdown phase relative to FR, cycles in [0, 1)
    spread: np.ndarray  # (4,) circular standard deviation of those phases, cycles
    cycles: int  # number of complete FR cycles used
    stride_period: float  # mean FR cycle length, s (NaN without a complete cycle)


def footfall_from_samples(samples: Sequence[np.ndarray], cycles: np.ndarray, dt: float) -> Footfall:
    return Footfall(
        phase=np.array([circular_mean(s) for s in samples]),
        spread=np.array([circular_spread(s) for s in samples]),
        cycles=int(cycles.size),
        stride_period=float(cycles.mean() * dt) if cycles.size else math.nan,
    )


def footfall_phases(contact: Any, dt: float, debounce_steps: int = 1) -> Footfall:
    """Each leg's measured touchdown phase relative to FR, in cycles ∈ [0, 1).

    For every FR cycle (between consecutive FR touchdowns) the phase of leg i's touchdown within
    it, (t_i − t_FR)/(cycle length); then the circular mean over cycles (``phase``) and the
    circular standard deviation (``spread``). ``contact`` is (T, 4) bool, legs [FR, FL, RR, RL];
    ``dt`` (s) only sets ``stride_period``. Runs shorter than ``debounce_steps`` are dropped
    first (:func:`debounce_contact`). Phases are NaN for a leg that never touches down inside a
    complete FR cycle."""
    c = debounce_contact(contact, debounce_steps)
    samples, cycles = footfall_samples(c)
    return footfall_from_samples(samples, cycles, dt)


def expected_footfall_phases(phase_vector: Sequence[float]) -> np.ndarray:
    """Touchdown phase of each leg relative to FR implied by the CPG phase vector C (radians,
    legs [FR, FL, RR, RL]): (C_FR − C_i)/(2π) mod 1, cycles. Trot [π, 0, 0, π] → [0, .5, .5, 0]."""
    c = np.asarray(phase_vector, float)
    return np.mod((c[0] - c) / (2 * np.pi), 1.0)


def circular_distance(a: Any, b: Any) -> Any:
    """Distance between phases in cycles on the circle: |((a − b + ½) mod 1) − ½| ∈ [0, ½]."""
    d = np.abs(np.mod(np.asarray(a, float) - np.asarray(b, float) + 0.5, 1.0) - 0.5)
    return float(d) if d.ndim == 0 else d


def fidelity_error(measured: Any, expected: Any) -> np.ndarray:
    """Gait fidelity error per leg, cycles: circular distance between the measured and expected
    footfall phases (report the max over legs; ``metrics.FIDELITY_TARGET`` is the bar)."""
    return np.asarray(circular_distance(measured, expected), float).reshape(-1)
