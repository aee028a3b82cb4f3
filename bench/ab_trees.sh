#!/usr/bin/env bash
# Before/after of two commits on this machine, alternated (a change of host speed hits both alike):
#   bash bench/ab_trees.sh <old-commit> [rounds]
# Streaming 384x384 and a training step (seq 4, batch 1, as train.py runs it), 2 threads, for a
# worktree of <old-commit> and for the working tree, one after the other, `rounds` times.
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=${1:?usage: bench/ab_trees.sh <old-commit> [rounds]}
ROUNDS=${2:-3}
PY=${PY:-$PWD/.venv/bin/python}
# The benches' result files of these A/B runs go to a scratch folder, not bench/results.
export BENCH_RESULTS_DIR=${BENCH_RESULTS_DIR:-$(mktemp -d)}
TREE=$(mktemp -d)/old
git worktree add -f "$TREE" "$OLD" -q
trap 'git worktree remove --force "$TREE"' EXIT
grep -m1 "model name" /proc/cpuinfo || true
grep -o -w -m1 -e avx2 -e avx512f -e avx512_bf16 -e amx_tile /proc/cpuinfo | sort -u | tr '\n' ' ' || true; echo
for round in $(seq "$ROUNDS"); do
  for dir in "$TREE" "$PWD"; do
    name=$([ "$dir" = "$TREE" ] && echo "old $OLD" || echo "working tree")
    inference=$(cd "$dir/bench" && PYTHONPATH="$dir/src" $PY bench_inference.py --sizes 384x384 --frames 10 --name ab_trees_tmp 2>&1 | grep -E "^384x384 " | tail -1)
    training=$(cd "$dir/bench" && PYTHONPATH="$dir/src" $PY bench_training.py --batches 1 --iterations 4 --warmup 1 --keep-freed-memory --name ab_trees_tmp 2>&1 | grep -E "^384x384 " | tail -1)
    echo "round $round, $name, load $(cut -d' ' -f1 /proc/loadavg)"
    echo "  streaming: $inference"
    echo "  training:  $training"
  done
done
