#!/usr/bin/env bash
# What we ran on the GPU machine (one H100) to produce BENCHMARKS.md and results/.
# Usage on the device, after the wheels are installed into /tmp/site (see shared/device/README.md):
#   bash tools/gpu_session.sh bench        # GPU tests + hgait bench at 4096/16384/65536
#   bash tools/gpu_session.sh exp1 SECS    # trot, pace, bound trained side by side for SECS seconds
#   bash tools/gpu_session.sh exp2 SECS    # multigait (jump, smooth) and the baseline, then eval + report
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
hg() { python3 -m cli "$@"; }

train_many() {  # train_many SECS ENVS spec...
  local secs=$1 envs=$2; shift 2
  local pids=()
  for s in "$@"; do
    hg train "specs/$s.yaml" --device cuda --num-envs "$envs" --iterations 100000 --max-time "$secs" \
      --checkpoint-every 50 --out "runs/$s" --force > "$OUT/train-$s.log" 2>&1 &
    pids+=($!)
  done
  wait "${pids[@]}"
  for s in "$@"; do tail -n 3 "$OUT/train-$s.log"; done
}

pack() {  # pack NAME run...: the small files of each run, in one archive ($OUT brings back 8 files)
  local name=$1; shift
  local files=()
  for s in "$@"; do
    for f in controller.pt provenance.json spec.yaml metrics.jsonl eval.json; do
      [ -f "runs/$s/$f" ] && files+=("runs/$s/$f")
    done
  done
  tar czf "$OUT/$name.tar.gz" "${files[@]}"
}

case "${1:-}" in
  bench)
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
    python3 -m pytest -q -p no:cacheprovider tests/test_gpu.py 2>&1 | tail -n 5
    hg bench --device cuda --num-envs 4096,16384,65536 --out "$OUT/bench.json" --plot "$OUT/bench.png"
    ;;
  exp1)
    train_many "${2:-270}" "${3:-8192}" trot pace bound
    pack exp1 trot pace bound
    ;;
  exp2)
    train_many "${2:-480}" "${3:-8192}" multigait multigait-smooth baseline
    pack exp2 multigait multigait-smooth baseline
    ;;
  eval)
    for s in "${@:2}"; do hg eval "runs/$s" --device cuda --out "runs/$s/eval.json"; done
    pack eval "${@:2}"
    ;;
  *) echo "usage: $0 bench | exp1 SECS [ENVS] | exp2 SECS [ENVS] | eval RUN..." >&2; exit 2 ;;
esac
