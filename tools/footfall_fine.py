"""The footfall pattern at the physics rate. The eval samples foot contacts at the 100 Hz control rate, so at a
0.1 s CPG period a touchdown phase moves in steps of 0.1 cycle and the fidelity bar (0.05) cannot be read. This
walks a controller in plain MuJoCo (one robot per command) and measures the pattern from the contacts of every
physics step beside the control-rate measure of the same run.

    python tools/footfall_fine.py results/multigait --commands 1.2,1.5 --seconds 6 --warmup 2

Prints one JSON line per command: period, speed, and per rate the touchdown phase of each leg relative to FR,
the expected phase and the fidelity error (cycles).
"""

from __future__ import annotations

import argparse
import json

from hgait_warp.analysis import metrics
from hgait_warp.analysis.play import Player, load, physics_rate, rollout
from hgait_warp.sim.warp_log import configure

FOOTFALL = ("footfall_phase", "expected_footfall_phase", "fidelity_error", "fidelity_error_max", "stride_period")


def measure(player: Player, command: float, seconds: float, warmup: float) -> dict:
    traj = rollout(player, command, seconds)
    decimation = player.robot.decimation
    warmup_steps = int(round(warmup / player.robot.control_dt))
    (control,) = metrics.summarize_spec_by_command(traj, warmup_steps, player.spec)
    # the eval's debounce kept in seconds: DEBOUNCE_STEPS control steps of decimation physics steps each
    (fine,) = metrics.summarize_spec_by_command(
        physics_rate(traj), warmup_steps * decimation, player.spec, metrics.DEBOUNCE_STEPS * decimation
    )
    result = {k: control[k] for k in ("command", "gait", "period", "speed")}
    result["control_rate"] = {k: control[k] for k in FOOTFALL}
    result["physics_rate"] = {k: fine[k] for k in FOOTFALL}
    return metrics.summary_to_jsonable(result)


def main() -> None:
    configure()  # Warp's greeting and module loads off stdout, which carries the JSON
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("controller", help="a trained hierarchical controller (run folder or controller.pt)")
    parser.add_argument("--commands", default="1.2,1.5", help="m/s")
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--warmup", type=float, default=2.0)
    args = parser.parse_args()
    controller, spec, _ = load(args.controller)
    if spec.controller != "hierarchical":
        raise SystemExit(f"{args.controller}: an end-to-end controller has no gait pattern to measure")
    player = Player(controller, spec, substep_contacts=True)
    for command in (float(c) for c in args.commands.split(",")):
        print(json.dumps(measure(player, command, args.seconds, args.warmup)), flush=True)


if __name__ == "__main__":
    main()
