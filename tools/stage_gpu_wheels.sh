#!/usr/bin/env bash
# The wheels the GPU machine lacks, staged into .whl/part-N by ../shared/device/stage-wheels: the simulator
# and pydantic, plus rsl_rl (pure Python, with its imports) for `tools/gpu_session.sh learning`.
# A run carries the working tree and its part together, at most 64 MiB: the parts get what the tree (results/
# grows) leaves, less 1 MiB.
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
tree_mib=$(( ($(git ls-files -z | xargs -0 stat -c %s | paste -sd+ | bc) >> 20) + 1 ))
export PART_MB=${PART_MB:-$(( 63 - tree_mib ))} PY=${PY:-python3}
echo "working tree ${tree_mib} MiB: parts of ${PART_MB} MiB"
# Where the last two parts fit one run together (part N-1 and N plus the tree within 64 MiB), carry both in the
# last run: copy part N-1's chunk to /tmp/stage, then run part N's gather-install.sh.
export PKGS="warp-lang==1.19.0 mujoco-core==4.0.1 mujoco-warp==4.0.0 pydantic==2.14.4 pydantic-core==2.50.5
  typing-inspection annotated-types rsl-rl-lib==6.1.0 tensordict==0.15.7 GitPython==3.2.1 gitdb==4.0.12 smmap==5.0.3
  pyvers==0.2.3 cloudpickle==3.1.3"
if ls .gpu/warp-cache.tar.gz.* > /dev/null 2>&1; then  # packed by `gpu_session.sh startup` on an earlier machine
  echo "carry .gpu with the last part too: tools/gpu_session.sh unpacks its Warp kernel cache (no 1-2 min compile)"
fi
exec bash ../shared/device/stage-wheels
