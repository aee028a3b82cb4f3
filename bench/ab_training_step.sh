#!/usr/bin/env bash
# Training-step time of the default run's shape for two trees, alternated:
#   bash bench/ab_training_step.sh <old-commit> [rounds] [size]
# This checkout's bench/training_step_time.py (64x64, batch 3, 4 frames, KerasAdam and the U_rho
# loss as train.py uses them) runs once against a worktree of <old-commit>'s src/ and once against
# this working tree's, `rounds` times (default 3); each prints its median ms per step.
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=${1:?usage: bench/ab_training_step.sh <old-commit> [rounds] [size]}
ROUNDS=${2:-3}
SIZE=${3:-64x64}
PY=${PY:-$PWD/.venv/bin/python}
# The benches' result files of these A/B runs go to a scratch folder, not bench/results.
export BENCH_RESULTS_DIR=${BENCH_RESULTS_DIR:-$(mktemp -d)}
TREE=$(mktemp -d)/old
git worktree add -f "$TREE" "$OLD" -q
trap 'git worktree remove --force "$TREE"' EXIT
for round in $(seq "$ROUNDS"); do
  for src in "$TREE/src" "$PWD/src"; do
    name=$([ "$src" = "$TREE/src" ] && echo "old $OLD" || echo "working tree")
    echo "round $round, $name: $(cd bench && PYTHONPATH="$src" $PY training_step_time.py --size "$SIZE" | tail -1)"
  done
done
