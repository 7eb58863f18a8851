"""Evaluate a trained controller with fields of its spec changed at inference, without retraining: does a
trained policy bound when its thigh amplitude is floored (cpg.amplitude_min), walk faster with a longer CPG
period range, cope with other PD gains? Only fields that leave the networks' inputs and outputs alone make sense.

    python tools/eval_overrides.py RUN --set cpg.amplitude_min=0.1 [--set ...] [--commands 0.9,1.2,1.5]
        [--envs 8] [--seconds 6] [--sweep 12] [--device cpu] [--out FILE.jsonl]

Prints (and with --out appends) one JSON line: the run, the overrides, and per command the tracking error,
power, CPG period, gait, footfall phases relative to FR and the largest fidelity error; with ``--sweep`` also
the 0.3 -> 1.5 m/s sweep's tracking error (e.g. a jump-trained controller under ``transition.mode=smooth``).
Without --set it is the run's own spec, the line to compare with.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hgait_warp.sim.warp_log import configure

KEYS = ("command", "tracking_error", "power", "period", "gait", "footfall_phase", "fidelity_error_max", "fall_rate")


def main(argv: list[str] | None = None) -> int:
    configure()  # Warp's greeting and module loads off stdout, which carries the JSON
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="run folder or controller.pt")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--commands", default="0.9,1.2,1.5", help="command velocities, m/s")
    parser.add_argument("--envs", type=int, default=8, help="envs per command")
    parser.add_argument("--seconds", type=float, default=6.0, help="seconds simulated per env")
    parser.add_argument("--warmup", type=float, default=2.0, help="seconds left out at the start")
    parser.add_argument("--sweep", type=float, default=0.0, help="seconds of the 0.3 -> 1.5 m/s sweep (0: none)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", type=Path, help="append the line to this JSONL file")
    args = parser.parse_args(argv)

    from gaitspec.overrides import OverrideError
    from hgait_warp.analysis.evaluate import evaluate

    commands = tuple(float(c) for c in args.commands.split(","))
    try:
        result = evaluate(
            args.run, args.device, commands=commands, envs_per_command=args.envs, seconds=args.seconds,
            warmup=args.warmup, sweep_seconds=args.sweep, spec_overrides=args.overrides,
        )  # fmt: skip
    except OverrideError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    line = {
        "run": str(args.run),
        "overrides": args.overrides,
        "envs_per_command": args.envs,
        "seconds": args.seconds,
        "warmup": args.warmup,
        "per_command": [{k: row.get(k) for k in KEYS} for row in result["per_command"]],
    }
    if "sweep" in result:
        line["sweep_tracking_error"] = result["sweep"]["tracking_error"]
    text = json.dumps(line)
    print(text)
    if args.out is not None:
        with open(args.out, "a") as out:
            out.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
