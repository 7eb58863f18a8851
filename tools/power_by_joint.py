"""Where a controller's mechanical power goes: Σ|τ·q̇| per joint in plain MuJoCo, at fixed commands.

    python tools/power_by_joint.py results/multigait [--commands 0.3,0.6,0.9,1.2,1.5] [--seconds 5] [--warmup 2]

One Laikago on MuJoCo's C engine (``hgait_warp.analysis.play.Player``, the loop of ``hgait play``), the joint PD
at the physics rate as in training; prints per command the measured speed, the CPG period, the total
power and each joint's share (W).

``--spectrum`` prints instead, per joint, how far its target moves (std, rad) and which share of that
motion's variance lies above 2.5 times the gait frequency (jitter, rather than the stride itself).

``--signed`` splits each joint's power into the work it does on the leg and the work it absorbs (W, "+ / −"):
a joint held against the leg's swing shows as absorbed power. A hierarchical controller's line adds the share of
control steps at which its thigh amplitude A is 0 (every thigh target at the nominal angle: the ReLU clipped it).
"""

from __future__ import annotations

import argparse

import numpy as np

from hgait_warp.analysis import play
from hgait_warp.sim.robot import joint_kinds, joint_names


def power_by_joint(player: play.Player, command: float, seconds: float, warmup: float) -> dict:
    """Mean power per joint (W), speed (m/s) and CPG period (s) over ``seconds`` after ``warmup``."""
    player.reset(command)
    dt = player.robot.control_dt
    records = [player.step(command) for _ in range(round((warmup + seconds) / dt))][round(warmup / dt) :]
    return {
        "command": command,
        "speed": float(np.mean([r.velocity for r in records])),
        "power": np.mean([r.joint_power for r in records], axis=0),
        "positive": np.mean([r.joint_positive_power for r in records], axis=0),
        "period": float(np.mean([r.period for r in records])),
        "targets": np.array([r.targets for r in records]),
    }


def zero_amplitude_share(targets: np.ndarray, spec) -> float:
    """The share of control steps whose thigh targets all sit at the nominal thigh angle: A = 0 there."""
    kinds = joint_kinds(spec.robot)
    thighs = targets[:, kinds.index("thigh") :: len(kinds)]
    return float(np.all(np.abs(thighs - spec.robot.nominal.thigh) < 1e-9, axis=1).mean())


def target_spectrum(targets: np.ndarray, period: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Per joint: the std of its target over time and the share of its variance above 2.5 / period Hz."""
    x = targets - targets.mean(0)
    power = np.abs(np.fft.rfft(x, axis=0)) ** 2
    freq = np.fft.rfftfreq(len(x), d=dt)
    total = power[1:].sum(0)
    high = power[freq > 2.5 / period].sum(0)
    return x.std(0), np.divide(high, total, out=np.zeros_like(total), where=total > 0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("controller", help="run folder or controller.pt")
    ap.add_argument("--commands", default="0.3,0.6,0.9,1.2,1.5")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--warmup", type=float, default=2.0)
    ap.add_argument(
        "--spectrum", action="store_true", help="each joint target's std and its share above 2.5x the gait frequency"
    )
    ap.add_argument("--signed", action="store_true", help="each joint's power as done / absorbed (W)")
    args = ap.parse_args()
    if args.signed and args.spectrum:
        ap.error("--signed and --spectrum: one at a time")
    controller, spec, _ = play.load(args.controller)
    if args.spectrum and spec.controller != "hierarchical":
        ap.error(f"--spectrum: {args.controller} is end-to-end; it has no gait period to split the motion at")
    player = play.Player(controller, spec)
    names = [n.removesuffix("_joint") for n in joint_names(spec.robot)]
    zero = args.signed and spec.controller == "hierarchical"
    names += ["steps at A = 0"] * zero
    print(f"| v* | v | period | power | {' | '.join(names)} |")
    print("|" + "---|" * (4 + len(names)))
    for command in (float(c) for c in args.commands.split(",")):
        r = power_by_joint(player, command, args.seconds, args.warmup)
        if args.spectrum:
            std, high = target_spectrum(r["targets"], r["period"], player.robot.control_dt)
            cells = " | ".join(f"{s:.3f} ({h:.0%})" for s, h in zip(std, high))
        elif args.signed:
            cells = " | ".join(f"{p:.0f} / {t - p:.0f}" for p, t in zip(r["positive"], r["power"]))
            if zero:
                cells += f" | {zero_amplitude_share(r['targets'], spec):.0%}"
        else:
            cells = " | ".join(f"{p:.0f}" for p in r["power"])
        print(f"| {command:g} | {r['speed']:.2f} | {r['period']:.2f} | {r['power'].sum():.0f} | {cells} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
