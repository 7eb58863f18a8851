"""Copy a trained run into results/ as evidence: results/seeds/<controller>/seed-<n>/ and, with --main,
results/<controller>/ as well (the spec's own seed).

    python tools/ship_run.py RUN_DIR CONTROLLER [--main] [--force]

Copies controller.pt, spec.yaml, provenance.json, eval.json, eval.txt and metrics.jsonl (gzipped). The
seed comes from the run's spec.yaml (the top-level ``seed``). An existing result is replaced only with --force (results/ is evidence:
never replace a shipped result with a lesser run without saying so).
"""

from __future__ import annotations

import argparse
import gzip
import shutil
import sys
from pathlib import Path

import yaml

RESULTS = Path(__file__).resolve().parents[1] / "results"
FILES = ("controller.pt", "spec.yaml", "provenance.json", "eval.json", "eval.txt")


def ship(run: Path, dest: Path, force: bool) -> None:
    if dest.exists() and not force:
        raise SystemExit(f"{dest}: exists (pass --force to replace it)")
    missing = [f for f in FILES[:4] if not (run / f).is_file()]
    if missing:
        raise SystemExit(f"{run}: missing {', '.join(missing)}")
    dest.mkdir(parents=True, exist_ok=True)
    for name in FILES:
        if (run / name).is_file():
            shutil.copy2(run / name, dest / name)
    if (run / "metrics.jsonl").is_file():
        with open(run / "metrics.jsonl", "rb") as src, gzip.open(dest / "metrics.jsonl.gz", "wb", mtime=0) as out:
            shutil.copyfileobj(src, out)
    print(f"{run} -> {dest}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("controller")
    ap.add_argument("--main", action="store_true", help="also results/<controller>/ (the spec's own seed)")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args()
    seed = (yaml.safe_load((args.run / "spec.yaml").read_text()) or {}).get("seed")
    if not isinstance(seed, int):
        print(f"{args.run}/spec.yaml: no seed", file=sys.stderr)
        return 2
    ship(args.run, RESULTS / "seeds" / args.controller / f"seed-{seed}", args.force)
    if args.main:
        ship(args.run, RESULTS / args.controller, args.force)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
