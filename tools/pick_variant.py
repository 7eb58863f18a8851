"""Pick the winner of a sweep and write the next sweep file: its seeds, and the lines that take its options.

    python tools/pick_variant.py runs/sweep.json PAPER_CONTROLLER --seeds 2,3 [--with NAME SPEC] > next.txt

The winner beats the paper (the package's paper.json, as ``hgait report``) at the most commands, then draws the least mean power
at 0.6-1.5 m/s (issue 17's energy target), then tracks best. ``--with NAME "SPEC [OPTIONS]"`` adds a line
for another spec with its own options and the winner's (e.g. the smooth transition), seed 1. The choice and its reasons go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hgait_warp.analysis.report import load_paper


def variants(sweep: dict) -> dict[str, dict]:
    """The runs of a sweep.json, whatever its grouping (one group per sweep file)."""
    runs = {}
    for group in sweep.values():
        if isinstance(group, dict):
            runs.update({name: run for name, run in group.items() if isinstance(run, dict) and "tracking_error" in run})
    return runs


def score(run: dict, paper: dict[str, float]) -> tuple[float, float, float]:
    track = run["tracking_error"]
    beats = sum(track[c] < paper[c] for c in paper if c in track)
    power = [run["power"][c] for c in ("0.6", "0.9", "1.2", "1.5") if c in run.get("power", {})]
    return (-beats, sum(power) / max(len(power), 1), max(track.values()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("controller", help="the paper's row to beat, e.g. multigait")
    ap.add_argument("--seeds", default="2,3")
    ap.add_argument("--with", dest="extra", nargs=2, action="append", default=[], metavar=("NAME", "SPEC"))
    args = ap.parse_args()
    table = load_paper()
    paper = {f"{c:g}": e for c, e in zip(table["commands"], table["tracking_error"][args.controller], strict=True)}
    runs = {
        name: run
        for name, run in variants(json.loads(args.sweep.read_text())).items()
        if Path(run["spec"]).stem == args.controller
    }
    if not runs:
        print(f"{args.sweep}: no evaluated runs", file=sys.stderr)
        return 2
    ranked = sorted(runs, key=lambda name: score(runs[name], paper))
    for name in ranked:
        beats, power, worst = score(runs[name], paper)
        print(
            f"# {name}: beats the paper at {-beats}/5, mean power 0.6-1.5 {power:.0f} W, worst error {worst:.3f}",
            file=sys.stderr,
        )
    best = runs[ranked[0]]
    opts = list(best["options"])
    if "--seed" in opts:  # the winner's own seed is not part of the recipe
        i = opts.index("--seed")
        del opts[i : i + 2]
    base = ranked[0].rsplit("-s", 1)[0]
    print(f"# winner {ranked[0]}: {' '.join(opts)}", file=sys.stderr)
    for seed in args.seeds.split(","):
        print(f"{base}-s{seed} {best['spec']} {' '.join(opts)} --seed {seed}")
    for name, spec in args.extra:
        print(f"{name}-{base} {spec} {' '.join(opts)} --seed 1")  # the winner's --set come last and win
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
