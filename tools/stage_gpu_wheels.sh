#!/usr/bin/env bash
# The wheels the GPU machine lacks, staged into .whl/part-N by ../shared/device/stage-wheels: the simulator
# and pydantic, plus rsl_rl (pure Python, with its imports) for `tools/gpu_session.sh learning`.
# 52 MiB parts leave room for the working tree in a run's 64 MiB carry.
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
export PART_MB=${PART_MB:-52} PY=${PY:-python3}
export PKGS="warp-lang==1.19.0 mujoco-core==4.0.1 mujoco-warp==4.0.0 pydantic==2.14.4 pydantic-core==2.50.5
  typing-inspection annotated-types rsl-rl-lib==6.1.0 tensordict==0.15.7 GitPython==3.2.1 gitdb==4.0.12 smmap==5.0.3
  pyvers==0.2.3 cloudpickle==3.1.3"
exec bash ../shared/device/stage-wheels
