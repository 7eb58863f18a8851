"""Merge ``hgait bench --out`` files of one machine and commit (each env count in its own process, so that a count
that does not fit leaves the others: `bash tools/gpu_session.sh scale`) into one result and its figure.

    python tools/merge_bench.py runs/bench-*.json --out results/bench-h100-scale.json --plot results/bench-h100-scale.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--plot", type=Path, help="a throughput-vs-envs PNG (hgait bench --plot's)")
    args = parser.parse_args(argv)
    from hgait_warp.analysis.bench import merge, plot

    try:
        results = [json.loads(f.read_text()) for f in args.files]
        merged = merge(results)
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    args.out.write_text(json.dumps(merged, indent=2) + "\n")
    if args.plot is not None:
        plot(merged, args.plot)
    counts = ", ".join(f"{row['num_envs']:,}" for row in merged["rows"])
    print(f"{len(merged['rows'])} rows ({counts}) → {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
