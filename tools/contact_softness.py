"""Does MuJoCo's soft contact cost the power? A controller in plain MuJoCo with every geom's contact time constant
(``geom_solref[:, 0]``, MuJoCo's default 0.02 s, as trained) set stiffer at inference: speed, tracking error and
mechanical power per command.

    python tools/contact_softness.py results/multigait --timeconsts 0.02,0.01,0.005 --commands 0.6,1.2,1.5

Prints one JSON line per time constant and command. MuJoCo wants the time constant at least twice the physics
step (0.005 s at 2.5 ms).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from hgait_warp.analysis import play


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("controller", help="run folder or controller.pt")
    ap.add_argument("--timeconsts", default="0.02,0.01,0.005", help="contact time constants, s")
    ap.add_argument("--commands", default="0.6,1.2,1.5")
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--warmup", type=float, default=2.0)
    args = ap.parse_args()
    controller, spec, _ = play.load(args.controller)
    timeconsts = [float(t) for t in args.timeconsts.split(",")]
    for timeconst in timeconsts:
        if timeconst < 2 * spec.timing.sim_dt:
            ap.error(f"--timeconsts {timeconst}: below twice the physics step ({2 * spec.timing.sim_dt} s)")
    for timeconst in timeconsts:
        player = play.Player(controller, spec)
        player.model.geom_solref[:, 0] = timeconst
        for command in (float(c) for c in args.commands.split(",")):
            traj = play.rollout(player, command, args.warmup + args.seconds)  # NaN from a fall on
            kept = slice(round(args.warmup / traj["dt"]), None)
            v, power = traj["velocity"][kept, 0], traj["power"][kept, 0]
            row = {
                "controller": args.controller,
                "timeconst": timeconst,
                "command": command,
                "speed": round(float(np.nanmean(v)), 3),
                "tracking_error": round(float(np.nanmean(np.abs(v - command))), 3),
                "power": round(float(np.nanmean(power)), 1),
                "fell": not bool(traj["alive"][-1, 0]),
            }
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
