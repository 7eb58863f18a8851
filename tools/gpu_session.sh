#!/usr/bin/env bash
# What we ran on the GPU machine to produce BENCHMARKS.md and results/.
# On the device, after the wheels are installed into /tmp/site (see shared/device/README.md):
#   bash tools/gpu_session.sh bench            # GPU tests + hgait bench at 4096/16384/65536 envs
#   bash tools/gpu_session.sh train SECS ENVS  # all shipped experiment controllers side by side, then eval
#   bash tools/gpu_session.sh all TOTAL ENVS   # both in one call of TOTAL seconds: training gets what the
#                                              # bench leaves, less EVAL_MARGIN for eval and packing
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
# the device gets a copy of the tree without .git: name the commit for the provenance files
export HGAIT_COMMIT=${HGAIT_COMMIT:-$(git rev-parse --short HEAD 2>/dev/null || echo unknown)}
OUT=${OUT:-/tmp/out}
DEVICE=${DEVICE:-cuda}
mkdir -p "$OUT"
hg() { python3 -m cli "$@"; }
CONTROLLERS=${CONTROLLERS:-"trot pace bound multigait multigait-smooth baseline"}

phase=${1:-}
shift || true
if [ "$phase" = all ]; then
  total=${1:-560}
  timeout "${BENCH_LIMIT:-240}" bash "$0" bench "${BENCH_COUNTS:-4096,16384,65536}" 2>&1 | tee "$OUT/bench.log"
  set -- $((total - SECONDS - ${EVAL_MARGIN:-90})) "${2:-8192}"
  echo "== training for $1 s"
  phase=train
fi

case "$phase" in
  bench)
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
    python3 -m pytest -q -p no:cacheprovider tests/test_gpu.py 2>&1 | tail -n 15
    hg bench --device "$DEVICE" --num-envs "${1:-4096,16384,65536}" --repeats 20 --train-iterations 2 \
      --out "$OUT/bench.json" --plot "$OUT/bench.png"
    ;;
  train)
    secs=${1:-420} envs=${2:-8192}
    for s in $CONTROLLERS; do  # one process per controller, sharing the GPU
      hg train "specs/$s.yaml" --device "$DEVICE" --num-envs "$envs" --iterations 100000 --max-time "$secs" \
        --checkpoint-every 50 --out "runs/$s" --force --no-tensorboard > "runs-$s.log" 2>&1 &
    done
    wait
    for s in $CONTROLLERS; do echo "== $s"; tail -n 4 "runs-$s.log"; cp "runs-$s.log" "runs/$s/train.log" 2>/dev/null; done
    for s in $CONTROLLERS; do
      hg eval "runs/$s" --device "$DEVICE" --envs 128 --seconds 6 --sweep 10 --out "runs/$s/eval.json" > "runs/$s/eval.txt" 2>&1 &
    done
    wait
    for s in $CONTROLLERS; do echo "== $s"; tail -n 12 "runs/$s/eval.txt"; done
    tar czf "$OUT/runs.tar.gz" runs/*/controller.pt runs/*/provenance.json runs/*/spec.yaml \
      runs/*/metrics.jsonl runs/*/eval.json runs/*/eval.txt runs/*/train.log 2>/dev/null
    ls -la "$OUT"
    ;;
  *) echo "usage: $0 bench [ENV_COUNTS] | train SECS ENVS" >&2; exit 2 ;;
esac
