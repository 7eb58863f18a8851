#!/usr/bin/env bash
# The wheels the GPU machine lacks, staged into .whl/part-N by ../shared/device/stage-wheels: the simulator
# and pydantic, plus rsl_rl (pure Python, with its imports) for `tools/gpu_session.sh learning`.
# A run carries the working tree and its part together, at most 64 MiB: the parts get what the tree (results/
# grows) leaves, less 1 MiB.
# With results/sweeps aside (tools/gpu_lean_tree.sh aside) the tree is about 15 MiB and one run carries four parts.
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
tree_mib=$(( ($(git ls-files -z | xargs -0 stat -c %s | paste -sd+ | bc) >> 20) + 1 ))
part_mb=${PART_MB:-$(( 63 - tree_mib ))}
export PY=${PY:-python3}
echo "working tree ${tree_mib} MiB: parts of ${part_mb} MiB"
# Where the last two parts fit one run together (part N-1 and N plus the tree within 64 MiB), carry both in the
# last run: copy part N-1's chunk to /tmp/stage, then run part N's gather-install.sh.
export PKGS="warp-lang==1.19.0 mujoco-core==4.0.1 mujoco-warp==4.0.0 pydantic==2.14.4 pydantic-core==2.50.5
  typing-inspection annotated-types rsl-rl-lib==6.1.0 tensordict==0.15.7 GitPython==3.2.1 gitdb==4.0.12 smmap==5.0.3
  pyvers==0.2.3 cloudpickle==3.1.3"
if ls .gpu/warp-cache.tar.gz.* > /dev/null 2>&1; then  # packed by `gpu_session.sh startup` on an earlier machine
  echo "carry .gpu with the last part too: tools/gpu_session.sh unpacks its Warp kernel cache (no 1-2 min compile)"
fi
# The shared script splits into at most 10 chunks (one-digit suffixes): let it cut chunks of twice part_mb, then cut each
# into pieces of part_mb, one part each. gather-install.sh joins /tmp/stage/chunk.* in name order, so a piece
# is named after its chunk (chunk.0.a, chunk.0.b, ...) and the join is the same bundle, checked by its sha256.
PART_MB=$(( part_mb * 2 )) bash ../shared/device/stage-wheels > /dev/null
mkdir -p .whl/pieces
for c in .whl/part-*/chunk.*; do split -b "${part_mb}m" -a 1 "$c" ".whl/pieces/$(basename "$c")."; done
mv .whl/part-*/gather-install.sh .whl/pieces/ && rm -rf .whl/part-*
n=0
for piece in .whl/pieces/chunk.*; do n=$((n+1)); mkdir -p ".whl/part-$n"; mv "$piece" ".whl/part-$n/"; done
mv .whl/pieces/gather-install.sh ".whl/part-$n/" && rmdir .whl/pieces
echo "staged $n parts:"; du -sh .whl/part-*
for k in $(seq 1 $((n-1))); do echo "run $k: carry [\".whl/part-$k\"]  command: mkdir -p /tmp/stage && cp .whl/part-$k/chunk.* /tmp/stage/"; done
echo "run $n: carry [\".whl/part-$n\"]  command: bash .whl/part-$n/gather-install.sh && export PYTHONPATH=/tmp/site:\$PWD && <your work>"
