"""Walk the Laikago open loop in plain MuJoCo: thighs on the CPG (nominal + action_scale A sin(theta_i)), calves
bent by action_scale LIFT while the schedule says swing (cos theta_i < 0), no policy. Prints the mean forward
speed, power, how often the feet touch down in the scheduled stance and swing (results/experiments.md: why a
positive amplitude first costs tracking), and how the thighs follow their targets: the amplitude of the
joint's swing and its lag behind the target (first harmonic over the legs, after the first 0.3 s).

    python tools/openloop_cpg.py specs/trot.yaml --amplitude 0.3 0.6 -0.6 --period 0.5 --lift 0 0.1
    python tools/openloop_cpg.py specs/trot.yaml --amplitude 0.6 --period 0.2 0.5 --lift 0 --set robot.kp=40
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from gaitspec.io import load_spec
from gaitspec.overrides import apply_overrides
from hgait_warp.sim import robot as laikago
from hgait_warp.sim.mujoco_loop import MujocoLaikago


def walk(spec, phase: np.ndarray, amplitude: float, period: float, lift: float, seconds: float) -> dict:
    robot, scale = MujocoLaikago(spec), spec.robot.action_scale
    dt, x0 = robot.control_dt, float(robot.data.qpos[0])
    kinds = laikago.joint_kinds(spec.robot)
    thigh, calf = kinds.index("thigh"), kinds.index("calf")
    nominal = laikago.nominal_joint_pos(spec.robot).reshape(4, len(kinds))  # legs [FR, FL, RR, RL]
    qadr = laikago.joint_qpos_adr(robot.model, spec.robot).reshape(4, len(kinds))[:, thigh]
    energy, stance_contact, swing_contact, steps, fell = 0.0, 0.0, 0.0, 0, None
    swings = []  # (time, target - nominal, joint - nominal) of the four thighs
    for k in range(int(seconds / dt)):
        theta = 2 * np.pi / period * k * dt + phase
        swing = np.cos(theta) < 0
        targets = nominal.copy()
        targets[:, thigh] += scale * amplitude * np.sin(theta)
        targets[:, calf] -= scale * lift * swing
        step = robot.step(targets.reshape(-1))
        contact = robot.foot_contact(spec.costs.contact_height)
        energy, steps = energy + step.energy, steps + 1
        swings.append(((k + 1) * dt, targets[:, thigh] - nominal[:, thigh], robot.data.qpos[qadr] - nominal[:, thigh]))
        stance_contact += (contact & ~swing).sum() / max((~swing).sum(), 1)
        swing_contact += (contact & swing).sum() / max(swing.sum(), 1)
        if step.fell:
            fell = round(k * dt, 2)
            break
    t = steps * dt
    amplitude_joint, lag = _thigh_following(swings, period, phase)
    return {
        "thigh_amplitude": amplitude_joint,
        "thigh_lag_deg": lag,
        "speed": (float(robot.data.qpos[0]) - x0) / t,
        "power": energy / t,
        "stance_contact": stance_contact / steps,
        "swing_contact": swing_contact / steps,
        "fell_at": fell,
    }


def _thigh_following(swings: list, period: float, phase: np.ndarray, skip: float = 0.3) -> tuple[float, float]:
    """The thighs' mean swing amplitude (rad) and lag behind their targets (degrees), from least-squares
    fits of a sine at the CPG frequency to each leg's target and joint angle after ``skip`` s."""
    kept = [s for s in swings if s[0] > skip]
    if len(kept) < 4:
        return float("nan"), float("nan")
    t = np.array([s[0] for s in kept])
    w = 2 * np.pi / period
    basis = np.c_[np.sin(w * t), np.cos(w * t), np.ones_like(t)]
    amplitudes, lags = [], []
    for leg in range(len(phase)):
        fits = [np.linalg.lstsq(basis, np.array([s[i][leg] for s in kept]), rcond=None)[0] for i in (1, 2)]
        (ts, tc, _), (js, jc, _) = fits
        amplitudes.append(np.hypot(js, jc))
        lags.append(np.degrees(np.arctan2(tc, ts) - np.arctan2(jc, js)) % 360.0)
    return float(np.mean(amplitudes)), float(np.mean(lags))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("spec")
    ap.add_argument("--gait", help="the spec's gait whose phases the legs keep (default: its first)")
    ap.add_argument("--amplitude", type=float, nargs="+", default=[0.0, 0.3, 0.6, -0.6])
    ap.add_argument("--period", type=float, nargs="+", default=[0.5])
    ap.add_argument("--lift", type=float, nargs="+", default=[0.0, 0.1])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a spec field")
    args = ap.parse_args()
    spec = apply_overrides(load_spec(args.spec), args.set)
    gait = spec.gaits[args.gait or next(iter(spec.gaits))]
    phase = np.asarray(gait.phase, dtype=float)
    for amplitude, period, lift in itertools.product(args.amplitude, args.period, args.lift):
        r = walk(spec, phase, amplitude, period, lift, args.seconds)
        print(
            f"A {amplitude:+.2f}  T {period:.2f} s  lift {lift:.2f}: {r['speed']:+.2f} m/s, {r['power']:4.0f} W, "
            f"feet down {r['stance_contact']:.2f} of the scheduled stance, {r['swing_contact']:.2f} of the swing, "
            f"thighs swing {r['thigh_amplitude']:.3f} rad "
            f"(target {abs(spec.robot.action_scale * amplitude):.3f}) {r['thigh_lag_deg']:.0f}° late"
            + (f", fell at {r['fell_at']} s" if r["fell_at"] is not None else "")
        )


if __name__ == "__main__":
    main()
