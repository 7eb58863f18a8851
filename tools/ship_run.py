"""Ship a trained run into results/ as evidence: results/seeds/<controller>/seed-<n> and, with --main,
results/<controller>/ as well (the spec's own seed).

    python tools/ship_run.py RUN_DIR CONTROLLER [--main] [--force]

A run already inside results/ (a shipped sweep's folder, results/sweeps/NAME/RUN) is linked, not copied: the seed
is a relative link to it, as results/seeds/README.md describes. A run elsewhere (runs/NAME) is copied:
controller.pt, spec.yaml, provenance.json, eval.json, eval.txt and metrics.jsonl (gzipped without a timestamp).
The seed comes from the run's spec.yaml (the top-level ``seed``).

With --main, a shipped results/<controller> of another spec (another ``spec_hash`` in its provenance, the seed aside)
is superseded, not overwritten: it moves to results/superseded/<controller>-<its commit>, and its seeds to
results/seeds/<controller>-<its commit> (seed 1 re-linked to the moved folder); add its row to
results/superseded/README.md by hand (why it was replaced, and where it is still better). A shipped result of the
same spec is replaced only with --force (results/ is evidence: never replace a shipped result with a lesser run
without saying so).

Then, for the shipped controller, the CPU evidence the other shipped folders carry (commands as results/README.md
and results/experiments.md quote them): ``hgait play results/C --headless --seconds 6 --json > results/C/sim-to-sim.json``,
``python tools/footfall_fine.py results/C --commands 0.3,0.6,0.9,1.2,1.5 > results/C/footfall-fine.jsonl`` and
``hgait eval results/C --device cpu --envs 16 --seconds 4 --warmup 1 --sweep 0 --robustness --force
--out results/robustness-cpu/C.json``.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import shutil
import sys
from pathlib import Path

import yaml

from gaitspec import load_spec

RESULTS = Path(__file__).resolve().parents[1] / "results"
FILES = ("controller.pt", "spec.yaml", "provenance.json", "eval.json", "eval.txt")


def copy_run(run: Path, dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    for name in FILES:
        if (run / name).is_file():
            shutil.copy2(run / name, dest / name)
    if (run / "metrics.jsonl.gz").is_file():  # a run shipped already (a sweep's): packed as it is
        shutil.copy2(run / "metrics.jsonl.gz", dest / "metrics.jsonl.gz")
    elif (run / "metrics.jsonl").is_file():
        # as `gzip -n`: neither the name nor a timestamp in the header, so that a re-ship leaves the bytes alone
        with open(run / "metrics.jsonl", "rb") as src, open(dest / "metrics.jsonl.gz", "wb") as raw:
            with gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) as out:
                shutil.copyfileobj(src, out)


def link(target: Path, at: Path) -> None:
    """``at`` becomes a relative link to ``target`` (both inside results/)."""
    at.parent.mkdir(parents=True, exist_ok=True)
    at.symlink_to(os.path.relpath(target.resolve(), at.parent.resolve()))


def spec_of(folder: Path) -> str:
    """The hash of the run's spec with its seed set aside: equal for two seeds of one spec."""
    spec = load_spec(folder / "spec.yaml")
    return spec.model_copy(update={"seed": 0}).hash()


def supersede(controller: str, results: Path) -> Path:
    """Move results/<controller> and its seeds aside under the commit that trained it; returns the new folder."""
    shipped = results / controller
    commit = str(json.loads((shipped / "provenance.json").read_text()).get("commit", "unknown"))[:7]
    moved = results / "superseded" / f"{controller}-{commit}"
    if moved.exists():
        raise SystemExit(f"{moved}: exists already; move {shipped} aside by hand")
    moved.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(shipped), str(moved))
    seeds, old_seeds = results / "seeds" / controller, results / "seeds" / f"{controller}-{commit}"
    if seeds.exists():
        shutil.move(str(seeds), str(old_seeds))
        seed_1 = old_seeds / "seed-1"
        if seed_1.is_symlink():  # it pointed at ../../<controller>
            seed_1.unlink()
            link(moved, seed_1)
    print(f"{shipped} -> {moved} (superseded; its seeds: {old_seeds}); add its row to {moved.parent}/README.md")
    return moved


def ship(run: Path, controller: str, main: bool, force: bool, results: Path = RESULTS) -> None:
    missing = [f for f in FILES[:4] if not (run / f).is_file()]
    if missing:
        raise SystemExit(f"{run}: missing {', '.join(missing)}")
    seed = (yaml.safe_load((run / "spec.yaml").read_text()) or {}).get("seed")
    if not isinstance(seed, int):
        raise SystemExit(f"{run}/spec.yaml: no seed")
    inside = results.resolve() in run.resolve().parents
    if main:
        shipped = results / controller
        if shipped.exists():
            if spec_of(shipped) != spec_of(run):
                supersede(controller, results)
            elif not force:
                raise SystemExit(f"{shipped}: exists, of the same spec (pass --force to replace it)")
            else:
                shutil.rmtree(shipped)
        copy_run(run, shipped)
        print(f"{run} -> {shipped}")
    dest = results / "seeds" / controller / f"seed-{seed}"
    if dest.exists() or dest.is_symlink():
        if not force:
            raise SystemExit(f"{dest}: exists (pass --force to replace it)")
        if dest.is_symlink():
            dest.unlink()
        else:
            shutil.rmtree(dest)
    if main:  # the spec's own seed is the shipped folder
        link(results / controller, dest)
    elif inside:
        link(run, dest)
    else:
        copy_run(run, dest)
    print(f"{dest} -> {os.readlink(dest) if dest.is_symlink() else 'a copy'}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("controller")
    ap.add_argument("--main", action="store_true", help="also results/<controller>/ (the spec's own seed)")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args()
    try:
        ship(args.run, args.controller, args.main, args.force)
    except SystemExit as exc:
        print(exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
