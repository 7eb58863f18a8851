#!/usr/bin/env bash
# What we ran on the GPU machine to produce BENCHMARKS.md and results/.
# On the device, after the wheels are installed into /tmp/site (tools/stage_gpu_wheels.sh, then the runs it prints):
#   bash tools/gpu_session.sh bench            # GPU tests + hgait bench at 4096/16384/65536 envs + the updates + a profile
#   bash tools/gpu_session.sh train SECS ENVS  # the shipped controllers ($CONTROLLERS) side by side, then eval
#   bash tools/gpu_session.sh sweep SECS ENVS FILE  # the variants of FILE (name spec [--set ...] per line)
#   bash tools/gpu_session.sh budget CAP FILE [SEEDS]  # FILE's runs at their specs' own budgets (iterations, envs;
#                                              # the budget curriculum needs them), CAP s at most, over SEEDS
#   bash tools/gpu_session.sh next CAP CONTROLLER SEEDS [NAME "SPEC OPTS"]  # the last sweep's winner
#                                              # (tools/pick_variant.py) over SEEDS, plus NAME with its options
#   bash tools/gpu_session.sh bench-one [ENVS] # issue 21: hgait bench at one env count (16 384) with the physics from
#                                              # the training's states, and the graphed profile: about a minute
#   bash tools/gpu_session.sh bench-ab TARBALL COMMIT [ENVS]  # issue 21: bench-one's bench in COMMIT's tree (a
#                                              # carried git archive) and in this one, in turns, same machine
#   bash tools/gpu_session.sh scale [COUNTS]   # issue 21: hgait bench at 4 096-65 536, 262 144 and the largest count
#                                              # that fits, one process each, merged (scale.json, scale.png)
#   bash tools/gpu_session.sh levers           # issue 21: bench_act and bench_update with torch.compile, torch and
#                                              # pydantic only: on a bare machine, carry a pydantic-only part
#                                              # (PKGS="pydantic==2.14.4 pydantic-core==2.50.5 typing-inspection
#                                              # annotated-types" bash ../shared/device/stage-wheels) and run its
#                                              # gather-install.sh first, before the full parts' copies
#   bash tools/gpu_session.sh startup          # issue 21: launch to first iteration, cold then warm kernel cache;
#                                              # packs the cache as $OUT/warp-cache.tar.gz.NN (carry them back
#                                              # in .gpu/ and later machines skip the compiles)
#   RESUME=1 SLICE=1 bash tools/gpu_session.sh budget CAP FILE  # one slice of CAP s of each run (resumable);
#                                              # the last slice without SLICE evaluates (RESUME=1 EVAL_ONLY=1:
#                                              # only evaluates, when the slices finished every run)
#   bash tools/gpu_session.sh checked CAP FILE [SEEDS]  # the rollout-graph GPU test first (it also fills the
#                                              # kernel cache), then budget CAP FILE, op by op if the test failed
#   bash tools/gpu_session.sh robust [CAP]     # issue 19: multigait-robust and baseline-robust side by side, then
#                                              # hgait eval --robustness of each into $OUT
#   bash tools/gpu_session.sh curves RUN...    # issue 19: hgait eval --robustness of each RUN, side by side
#   bash tools/gpu_session.sh learning [SEEDS] # issue 23 on the GPU: the baseline trained by rsl_rl, hgait and
#                                              # hgait's two rsl_rl-matching combinations (LEARNERS picks)
#   bash tools/gpu_session.sh learning-low [SEEDS] [PERIOD]  # the same on multigait's low level, period held
#   bash tools/gpu_session.sh all TOTAL ENVS   # bench + train in one call of TOTAL seconds: training gets
#                                              # what the bench leaves, less EVAL_MARGIN for eval and packing
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
export GIT_PYTHON_REFRESH=quiet  # rsl_rl imports GitPython, which would fail where no git binary is found
# the device gets a copy of the tree without .git: name the commit for the provenance files
export HGAIT_COMMIT=${HGAIT_COMMIT:-$(git rev-parse --short HEAD 2>/dev/null || echo unknown)}
OUT=${OUT:-/tmp/out}
DEVICE=${DEVICE:-cuda}
mkdir -p "$OUT"
hg() { python3 -m cli "$@"; }
# bench-one's bench: ENVS envs into FILE, BENCH_FLAGS added (bench-ab runs it in two trees)
# shellcheck disable=SC2086  # BENCH_FLAGS are flags
bench_one_json() {
  hg bench --device "$DEVICE" --num-envs "$1" --repeats 20 --train-iterations 2 ${BENCH_FLAGS:-} --out "$2"
}
# A Warp kernel cache an earlier machine built (the startup phase packs it; sm_90 serves H100 and H200), carried
# as .gpu/warp-cache.tar.gz.NN (parts of at most 15 MiB: what comes back from $OUT is cut at 16 MiB a file): a
# fresh machine then loads the kernels instead of compiling them for 1-2 minutes.
if ls .gpu/warp-cache.tar.gz.* > /dev/null 2>&1 && [ ! -e /tmp/warp-cache-unpacked ]; then
  mkdir -p ~/.cache/warp && cat .gpu/warp-cache.tar.gz.* | tar xz -C ~/.cache/warp && touch /tmp/warp-cache-unpacked
fi
CONTROLLERS=${CONTROLLERS:-"trot pace bound multigait multigait-smooth baseline"}

# runs/ (and the extra files given, e.g. checkpoints) as $OUT/runs.tar.gz.NN, parts of at most 15 MiB: what comes
# back from $OUT is cut at 16 MiB a file, and five runs' checkpoints pack to about 24 MB. `cat runs.tar.gz.* | tar xz`.
pack_runs() {
  rm -f "$OUT"/runs.tar.gz*
  tar cz runs/sweep.json runs/*/controller.pt runs/*/provenance.json runs/*/spec.yaml runs/*/metrics.jsonl \
    runs/*/eval.json runs/*/eval.txt runs/*/train.log "$@" 2>/dev/null | split -b 15M -d - "$OUT/runs.tar.gz."
  ls -la "$OUT"
}

# Train the runs of a sweep file side by side (hgait sweep: one process each, sharing the GPU) for SECS
# seconds each, evaluate each, and pack them into $OUT/runs.tar.gz.NN (pack_runs). $TRAIN_FLAGS go to hgait sweep
# (e.g. TRAIN_FLAGS=--no-cuda-graph).
sweep_runs() {
  local secs=$1 envs=$2 file=$3
  rm -rf runs  # what an earlier call on this machine left: already returned
  # shellcheck disable=SC2086  # TRAIN_FLAGS are flags
  hg sweep "$file" --device "$DEVICE" --num-envs "$envs" --iterations 100000 --max-time "$secs" --out runs \
    --eval-envs 128 --eval-seconds 6 --sweep 10 ${TRAIN_FLAGS:-} < /dev/null
  pack_runs
}

# The runs of a sweep file at their specs' own iterations and env counts, capped at CAP s each, over
# SEEDS (hgait sweep --seeds) if given; packed like sweep_runs. In slices (a machine
# may be taken back mid-call, and then nothing of the call comes back): RESUME=1 continues the runs in
# runs/ (on a fresh machine, those of a carried .gpu/runs.tar.gz.NN) and SLICE=1 trains only, packing the
# checkpoints too, so that the next call, or a later session, goes on from there.
budget_runs() {
  local cap=$1 file=$2 seeds=${3:-} mode=
  if [ -n "${RESUME:-}" ]; then
    if [ ! -d runs ] && ls .gpu/runs.tar.gz.* > /dev/null 2>&1; then cat .gpu/runs.tar.gz.* | tar xz; fi
    mode=--resume
    [ -n "${EVAL_ONLY:-}" ] && mode=--eval-only  # the runs trained in earlier slices; evaluate them, train nothing
  else
    rm -rf runs
  fi
  # shellcheck disable=SC2086
  hg sweep "$file" --device "$DEVICE" --max-time "$cap" --out runs --eval-envs 128 --eval-seconds 6 --sweep 10 \
    ${seeds:+--seeds "$seeds"} $mode ${SLICE:+--no-eval} ${TRAIN_FLAGS:-} < /dev/null
  # shellcheck disable=SC2086  # a glob, to expand
  pack_runs ${SLICE:+runs/*/checkpoints/latest.pt}
}

# Issue 23: SPEC trained by rsl_rl, hgait and hgait's rsl_rl-matching combinations, 8 192 envs x 150
# iterations, over SEEDS, into OUT (more compare_rsl_rl.py options after those three). LEARNERS picks some of
# them (default: all four; e.g. LEARNERS="rsl_rl combo-init" when device time is short).
COMBO='hgait policy.low.std_type=scalar ppo.grad_clip=per_network ppo.advantage_norm=rollout'
compare_learners() {
  local spec=$1 out=$2 seeds=$3 name
  shift 3
  local learners=()
  for name in ${LEARNERS:-rsl_rl hgait combo combo-init}; do
    case "$name" in
      rsl_rl | hgait) learners+=(--learner "$name") ;;
      combo) learners+=(--learner "combo=$COMBO") ;;
      combo-init) learners+=(--learner "combo-init=$COMBO policy.low.init=torch") ;;
      *) echo "LEARNERS: unknown learner $name (rsl_rl, hgait, combo, combo-init)" >&2; return 2 ;;
    esac
  done
  python3 tools/compare_rsl_rl.py "$spec" "$@" --device "$DEVICE" --num-envs 8192 --iterations 150 \
    --seeds "$seeds" "${learners[@]}" --out "$out" 2>&1 | grep -v "^Module "
}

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
    # issue 21: the same at 16 384 envs with the normaliser updated once per update instead of before every act
    # (rsl_rl's timing: 137.2 -> 128.8 torch ops a low-level step on the CPU, but on an H100 its float64 column sums
    # were about 13 ms of a 364 ms iteration; issue 23 found no learning difference)
    hg bench --device "$DEVICE" --num-envs 16384 --repeats 20 --train-iterations 2 --set ppo.normalizer_update=update \
      --out "$OUT/bench-normalizer-update.json"
    # issue 21: the same with each learner's loss torch.compile'd (hgait train --compile-updates), same call
    hg bench --device "$DEVICE" --num-envs 16384 --repeats 20 --train-iterations 2 --compile-updates \
      --out "$OUT/bench-compiled-updates.json"
    # issue 21's update levers: TF32 matmuls, fewer and larger minibatches (the updates as they are, op by op and as
    # CUDA graphs, are the first lines of the levers phase's bench-update-compile.jsonl below)
    python3 tools/bench_update.py specs/multigait.yaml --device "$DEVICE" --num-envs 16384 --matmul-precision high |
      tee "$OUT/bench-update.jsonl"
    python3 tools/bench_update.py specs/multigait.yaml --device "$DEVICE" --num-envs 16384 --minibatches 2 |
      tee -a "$OUT/bench-update.jsonl"
    # issue 21: the normaliser's update as two Warp kernels against its ≈ 40 torch ops (BENCHMARKS.md)
    python3 tools/bench_normalizer.py specs/multigait.yaml --device "$DEVICE" --num-envs 4096,16384,65536 --candidate warp |
      tee "$OUT/bench-normalizer.jsonl"
    # issue 21: the act and the loss torch.compile'd (the levers phase below)
    bash "$0" levers
    # where a training iteration's time goes at 16 384 envs (BENCHMARKS.md, "Where the training time goes")
    python3 tools/profile_iteration.py specs/multigait.yaml --device "$DEVICE" --num-envs 16384 --no-cuda-graph \
      > "$OUT/profile.txt" 2>&1
    python3 tools/profile_iteration.py specs/multigait.yaml --device "$DEVICE" --num-envs 16384 > "$OUT/profile-graph.txt" 2>&1
    grep -E "steps per iteration|^profiled" "$OUT/profile.txt" "$OUT/profile-graph.txt"
    ;;
  bench-one)
    # issue 21 in a minute beside a sweep session: the bench at one env count, its physics also timed from the
    # training's own states (physics_at_training_states_per_s), then the graphed profile of the same count
    # (BENCH_FLAGS=--compile-updates: the same with each learner's loss compiled, its profile too; BENCH_NAME=x
    # writes bench-one-x.json and profile-graph-x.txt, so that calls with other flags keep each other's files)
    tag=${BENCH_NAME:+-$BENCH_NAME}
    bench_one_json "${1:-16384}" "$OUT/bench-one$tag.json"
    # shellcheck disable=SC2086
    python3 tools/profile_iteration.py specs/multigait.yaml --device "$DEVICE" --num-envs "${1:-16384}" \
      ${BENCH_FLAGS:-} > "$OUT/profile-graph$tag.txt" 2>&1
    grep -E "steps per iteration|^profiled" "$OUT/profile-graph$tag.txt"
    ;;
  bench-ab)
    # issue 21: is a slower bench the card's or the code's? bench-one's bench in another commit's tree and in this
    # one, in turns (other, this, other, this) on the same warm machine. TARBALL: `git archive -o
    # .gpu/tree-C.tar.gz C -- hgait_warp gaitspec cli specs pyproject.toml`, carried; COMMIT names it (C)
    tarball=$1 other_commit=$2 other=/tmp/tree-other
    rm -rf "$other" && mkdir -p "$other" && tar xzf "$tarball" -C "$other"
    for round in 1 2; do
      for side in other this; do
        dir=$PWD commit=$HGAIT_COMMIT
        [ "$side" = other ] && dir=$other commit=$other_commit
        (cd "$dir" && PYTHONPATH=/tmp/site:$dir HGAIT_COMMIT=$commit \
          bench_one_json "${3:-16384}" "$OUT/bench-ab-$side-$round.json" 2>&1 | grep -E "^device|Error" | tail -2)
      done
    done
    ;;
  scale)
    # issue 21's scale: 4 096 / 16 384 / 65 536 envs in one process, then 262 144, then the largest count the
    # memory figure of that run promises (95 % of max_envs_estimate in steps of 16 384; 80 % if that does not fit),
    # each in its own process so that one that does not fit leaves the others; merged into $OUT/scale.json and
    # its figure. COUNTS instead: only those, one process each, not merged
    bench_to() {
      timeout "${SCALE_LIMIT:-200}" python3 -m cli bench --device "$DEVICE" --num-envs "$1" --repeats "${2:-5}" \
        --train-iterations "${3:-1}" --out "$OUT/bench-$4.json" 2>&1 | grep -E "^measured|out of memory|Error" | tail -3
      [ -s "$OUT/bench-$4.json" ]
    }
    if [ -n "${1:-}" ]; then
      for n in $1; do bench_to "$n" 5 1 "$n" || true; done
    else
      small=${SCALE_SMALL:-4096,16384,65536} mid=${SCALE_MID:-262144}
      bench_to "$small" 20 2 small || true
      bench_to "$mid" 5 1 "$mid" || true
      est=$(python3 -c "import json; print(json.load(open('$OUT/bench-$mid.json'))['rows'][0]['max_envs_estimate'])" \
        2>/dev/null || echo 0)
      for share in 95 80; do
        n=$(( est * share / 100 / 16384 * 16384 ))
        [ "$n" -gt "$mid" ] || break
        echo "== the memory figure's reach: $est envs; trying $n ($share %)"
        bench_to "$n" 5 1 "$n" && break
        rm -f "$OUT/bench-$n.json"
      done
      python3 tools/merge_bench.py "$OUT"/bench-*.json --out "$OUT/scale.json" --plot "$OUT/scale.png"
    fi
    ;;
  levers)
    # issue 21's fusion levers alone, torch only (no Warp wheels needed: it runs on a bare machine in a minute or two)
    nvidia-smi --query-gpu=name --format=csv,noheader
    timeout 200 python3 tools/bench_act.py specs/multigait.yaml --device "$DEVICE" --num-envs 16384 --compile |
      tee "$OUT/bench-act.jsonl"
    # the eager loss first: the baseline in the same call
    timeout 100 python3 tools/bench_update.py specs/multigait.yaml --device "$DEVICE" --num-envs 16384 |
      tee "$OUT/bench-update-compile.jsonl"
    timeout 200 python3 tools/bench_update.py specs/multigait.yaml --device "$DEVICE" --num-envs 16384 --compile |
      tee -a "$OUT/bench-update-compile.jsonl"
    ;;
  train)
    for s in $CONTROLLERS; do echo "$s specs/$s.yaml"; done > /tmp/controllers.txt
    sweep_runs "${1:-420}" "${2:-8192}" /tmp/controllers.txt
    ;;
  sweep)
    sweep_runs "${1:-420}" "${2:-8192}" "${3:?sweep FILE}"
    ;;
  startup)
    # issue 21: launch -> first iteration of the shipped multigait, on a cold Warp kernel cache (run this
    # first on a fresh machine) and then warm; provenance.json's startup_s splits the wait
    # the cold run compiles into an empty cache of its own (whatever ~/.cache/warp holds), which is then
    # packed for later machines, and the warm run loads from it
    export WARP_CACHE_PATH=/tmp/startup-warp-cache
    rm -rf "$WARP_CACHE_PATH"
    for cache in cold warm; do
      rm -rf "/tmp/startup-$cache"
      t0=$(date +%s.%N)
      # --verbose: each module's load line; a cold first_iteration near the warm one means the preload left nothing
      python3 -m cli --verbose train specs/multigait.yaml --device "$DEVICE" \
        --iterations 1 --out "/tmp/startup-$cache" --no-tensorboard < /dev/null > "$OUT/startup-$cache.log" 2>&1
      echo "$cache: $(python3 -c "print(round($(date +%s.%N) - $t0, 1))") s launch to exit" | tee -a "$OUT/startup.txt"
      echo "$cache: $(grep -c '(compiled)' "$OUT/startup-$cache.log") modules compiled" | tee -a "$OUT/startup.txt"
      python3 -c "import json,sys; p=json.load(open(sys.argv[1])); print(sys.argv[2], p['device'], p['startup_s'])" \
        "/tmp/startup-$cache/provenance.json" "$cache" | tee -a "$OUT/startup.txt"
    done
    tar cz -C "$WARP_CACHE_PATH" . | split -b 15M -d - "$OUT/warp-cache.tar.gz." && du -h "$OUT"/warp-cache.tar.gz.*
    mkdir -p ~/.cache/warp && cp -r "$WARP_CACHE_PATH"/. ~/.cache/warp/  # the phases after this one load from it
    unset WARP_CACHE_PATH
    ;;
  checked)
    # pytest's exit status decides (the project's -q prints no "1 passed" line to grep for)
    timeout "${TEST_LIMIT:-200}" python3 -m pytest -q -p no:cacheprovider -rA tests/test_gpu.py -k rollout_graph_equals \
      > "$OUT/test_gpu.txt" 2>&1
    status=$?
    tail -n 5 "$OUT/test_gpu.txt"
    [ "$status" = 0 ] || export TRAIN_FLAGS="${TRAIN_FLAGS:-} --no-cuda-graph"
    echo "TRAIN_FLAGS=${TRAIN_FLAGS:-}"
    budget_runs "${1:?CAP seconds}" "${2:?sweep FILE}" "${3:-}"
    ;;
  learning)
    compare_learners specs/baseline.yaml "$OUT/compare-gpu.jsonl" "${1:-1,2,3}"
    ;;
  learning-low)
    # the same for multigait's low level alone, every world's CPG period held at PERIOD s, without the quiet
    # amplitude noise (rsl_rl has one init std for every action)
    compare_learners specs/multigait.yaml "$OUT/compare-gpu-low.jsonl" "${1:-1,2,3}" --period "${2:-0.4}" \
      --set cpg.amplitude_std=null
    ;;
  budget)
    budget_runs "${1:?CAP seconds}" "${2:?sweep FILE}" "${3:-}"
    ;;
  robust)
    # issue 19: the robust specs side by side (tools/sweeps/robust-a.txt), then their robustness curves
    budget_runs "${1:-300}" tools/sweeps/robust-a.txt
    bash "$0" curves runs/multigait-robust runs/baseline-robust
    ;;
  curves)
    # issue 19: the robustness curves of each RUN (hgait eval --robustness at its defaults), side by side,
    # into $CURVES (default $OUT) as NAME-robustness.json
    dir=${CURVES:-$OUT}
    mkdir -p "$dir"
    for r in "$@"; do
      name=$(basename "$r")
      { time hg eval "$r" --device "$DEVICE" --robustness --out "$dir/$name-robustness.json" < /dev/null; } \
        > "$dir/$name-robustness.log" 2>&1 &
    done
    wait
    tail -n 2 "$dir"/*-robustness.log
    ;;
  next)
    cap=${1:?CAP seconds} controller=${2:?CONTROLLER} seeds=${3:?SEEDS e.g. 2,3}
    cp runs/sweep.json "$OUT/previous-sweep.json"
    python3 tools/pick_variant.py runs/sweep.json "$controller" --seeds "$seeds" ${4:+--with "$4" "$5"} > /tmp/next.txt
    cat /tmp/next.txt
    budget_runs "$cap" /tmp/next.txt
    ;;
  *) echo "usage: $0 bench [ENV_COUNTS] | bench-one [ENVS] | scale [COUNTS] | robust [CAP] | curves RUN... | train SECS ENVS | sweep SECS ENVS FILE | budget CAP FILE [SEEDS] | checked CAP FILE [SEEDS] | learning [SEEDS] | learning-low [SEEDS] [PERIOD] | next CAP CONTROLLER SEEDS [NAME SPEC] | all TOTAL ENVS" >&2; exit 2 ;;
esac
