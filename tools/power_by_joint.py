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

``--swing`` splits it by the leg's contact instead: per joint kind (the mean over the four legs, W a joint) the work
done / absorbed in stance and in swing, what the PD's damping term dissipates in each (kd q̇², W a joint: where it
nears the absorbed power, the joint only damps a motion something else drives), the joints' mean speed in each
(rad/s, read at the control steps' ends), and the swing feet's apex (the median over the swings of the highest
foot-centre height, m; c6 asks for ``costs.foot_clearance.target_height``).

``--set FIELD=VALUE`` (repeatable) walks the controller under a changed spec, as ``tools/eval_overrides.py`` does
in MuJoCo Warp: e.g. ``--set robot.kd=1.0`` at inference only.
"""

from __future__ import annotations

import argparse

import numpy as np

from gaitspec.overrides import OverrideError, apply_overrides
from hgait_warp.analysis import play
from hgait_warp.sim.robot import joint_kinds, joint_names


def power_by_joint(player: play.Player, command: float, seconds: float, warmup: float) -> dict:
    """Mean power per joint (W), speed (m/s) and CPG period (s) over ``seconds`` after ``warmup``, and the
    per-step arrays (steps, ...) the other modes split."""
    player.reset(command)
    dt = player.robot.control_dt
    records = [player.step(command) for _ in range(round((warmup + seconds) / dt))][round(warmup / dt) :]
    steps = {
        name: np.array([getattr(r, field) for r in records])
        for name, field in (
            ("targets", "targets"),
            ("contact", "contact"),
            ("foot_height", "foot_height"),
            ("joint_velocity", "joint_velocity"),
            ("joint_power", "joint_power"),
            ("joint_positive", "joint_positive_power"),
            ("joint_damping", "joint_damping_power"),
        )
    }
    return {
        "command": command,
        "speed": float(np.mean([r.velocity for r in records])),
        "power": steps["joint_power"].mean(0),
        "positive": steps["joint_positive"].mean(0),
        "period": float(np.mean([r.period for r in records])),
        **steps,
    }


def split_by_contact(
    power: np.ndarray, positive: np.ndarray, damping: np.ndarray, speed: np.ndarray, contact: np.ndarray, kinds
):
    """Per joint kind, over the four legs: (stance done, stance absorbed, swing done, swing absorbed) and the damping
    term's (stance, swing), W a joint averaged over every step (so stance + swing is the joint's power), and the mean
    |q̇| in stance and in swing. ``power``, ``positive``, ``damping``, ``speed``: (steps, nj), legs in order,
    ``kinds`` per leg; ``contact``: (steps, 4)."""
    nk = len(kinds)
    out = {}
    for k, kind in enumerate(kinds):
        cols = [leg * nk + k for leg in range(contact.shape[1])]
        p, done, damp, qd = power[:, cols], positive[:, cols], damping[:, cols], np.abs(speed[:, cols])
        absorbed, st = p - done, contact
        out[kind] = {
            "stance": (np.where(st, done, 0).mean(), np.where(st, absorbed, 0).mean()),
            "swing": (np.where(~st, done, 0).mean(), np.where(~st, absorbed, 0).mean()),
            "damping": (np.where(st, damp, 0).mean(), np.where(~st, damp, 0).mean()),
            "speed": (qd[st].mean() if st.any() else np.nan, qd[~st].mean() if (~st).any() else np.nan),
        }
    return out


def swing_apexes(height: np.ndarray, contact: np.ndarray) -> list[float]:
    """The highest foot height of every whole swing (a liftoff to the next touchdown, both seen), all legs."""
    apexes = []
    for leg in range(contact.shape[1]):
        up = np.flatnonzero(contact[:-1, leg] & ~contact[1:, leg]) + 1  # first step in the air
        down = np.flatnonzero(~contact[:-1, leg] & contact[1:, leg]) + 1  # first step on the ground again
        for start in up:
            later = down[down > start]
            if len(later):
                apexes.append(float(height[start : later[0], leg].max()))
    return apexes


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
    ap.add_argument("--swing", action="store_true", help="done / absorbed in stance and in swing, the swing apex")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE")
    args = ap.parse_args()
    if args.signed + args.spectrum + args.swing > 1:
        ap.error("--signed, --spectrum and --swing: one at a time")
    controller, spec, _ = play.load(args.controller)
    try:
        spec = apply_overrides(spec, args.overrides)
    except OverrideError as exc:
        ap.error(f"--set: {exc}")
    if args.spectrum and spec.controller != "hierarchical":
        ap.error(f"--spectrum: {args.controller} is end-to-end; it has no gait period to split the motion at")
    player = play.Player(controller, spec)
    if args.swing:
        return print_swing(player, spec, args)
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


def print_swing(player: play.Player, spec, args) -> int:
    kinds = joint_kinds(spec.robot)
    parts = ("stance", "swing", "damping stance / swing", "|q̇| stance / swing")
    cells = [f"{k} {part}" for k in kinds for part in parts]
    print(f"| v* | v | period | power | {' | '.join(cells)} | swing apex (m) |")
    print("|" + "---|" * (5 + len(cells)))
    for command in (float(c) for c in args.commands.split(",")):
        r = power_by_joint(player, command, args.seconds, args.warmup)
        split = split_by_contact(
            r["joint_power"], r["joint_positive"], r["joint_damping"], r["joint_velocity"], r["contact"], kinds
        )
        row = []
        for k in kinds:
            (sd, sa), (wd, wa) = split[k]["stance"], split[k]["swing"]
            (ds, dw), (vs, vw) = split[k]["damping"], split[k]["speed"]
            row += [f"{sd:.1f} / {sa:.1f}", f"{wd:.1f} / {wa:.1f}", f"{ds:.1f} / {dw:.1f}", f"{vs:.1f} / {vw:.1f}"]
        apex = swing_apexes(r["foot_height"], r["contact"])
        row.append(f"{np.median(apex):.3f}" if apex else "–")
        print(f"| {command:g} | {r['speed']:.2f} | {r['period']:.2f} | {r['power'].sum():.0f} | {' | '.join(row)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
