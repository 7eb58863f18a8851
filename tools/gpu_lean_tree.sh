#!/usr/bin/env bash
# Every device call carries the working tree with its carried paths, 64 MiB in all, and results/sweeps/ (the sweeps'
# evidence) is most of the tree while nothing on the GPU machine reads it. `aside` moves it out of the tree (into
# the ignored .gpu/) for the device calls, so that one call carries four wheel parts, or the runs tarball a resume
# needs; `back` returns it. Only a committed folder moves, so git can restore it whatever happens.
#   bash tools/gpu_lean_tree.sh aside   # before the first device call
#   bash tools/gpu_lean_tree.sh back    # after the last one, before anything reads results/
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
held=.gpu/sweeps-aside
tree_mib() { git ls-files -z | xargs -0 du -cb 2> /dev/null | tail -1 | awk '{print int($1 / 1048576) + 1}'; }
case "${1:-}" in
  aside)
    if [ -e "$held" ]; then echo "$held exists: run 'bash $0 back' first" >&2; exit 1; fi
    if [ ! -d results/sweeps ]; then echo "no results/sweeps to move" >&2; exit 1; fi
    if [ -n "$(git status --porcelain -- results/sweeps)" ]; then
      echo "results/sweeps has uncommitted changes: commit them first (git restores only what it holds)" >&2
      exit 1
    fi
    mkdir -p .gpu && mv results/sweeps "$held"
    echo "results/sweeps is in $held; the tree is $(tree_mib) MiB. 'bash $0 back' returns it." ;;
  back)
    if [ ! -d "$held" ]; then echo "nothing aside ($held is missing)" >&2; exit 1; fi
    if [ -e results/sweeps ]; then echo "results/sweeps exists again: compare it with $held by hand" >&2; exit 1; fi
    mv "$held" results/sweeps
    echo "results/sweeps is back; the tree is $(tree_mib) MiB." ;;
  *) echo "usage: bash $0 aside|back" >&2; exit 2 ;;
esac
