#!/usr/bin/env bash
# Generation time of train.py's synthetic set for two trees, alternated, and whether they wrote the
# same bytes:
#   bash bench/ab_synthetic_generation.sh <old-commit> [rounds]
# Runs this checkout's bench/bench_synthetic.py --train-set against a worktree of <old-commit>'s
# src/ and against this working tree's, `rounds` times (default 2); then `diff -r` of the last two
# sets (every JPEG, PNG and sensor_records.hdf5): a speed-up of the generator must not change the data.
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=${1:?usage: bench/ab_synthetic_generation.sh <old-commit> [rounds]}
ROUNDS=${2:-2}
PY=${PY:-$PWD/.venv/bin/python}
# The benches' result files of these A/B runs go to a scratch folder, not bench/results.
export BENCH_RESULTS_DIR=${BENCH_RESULTS_DIR:-$(mktemp -d)}
WORK=$(mktemp -d)
git worktree add -f "$WORK/old" "$OLD" -q
trap 'git worktree remove --force "$WORK/old"; rm -rf "$WORK"' EXIT
for round in $(seq "$ROUNDS"); do
  for side in old new; do
    src=$([ "$side" = old ] && echo "$WORK/old/src" || echo "$PWD/src")
    rm -rf "$WORK/set_$side"
    echo "round $round, $side: $(cd bench && PYTHONPATH="$src" $PY bench_synthetic.py --train-set --skip-frame --root "$WORK/set_$side" | tail -1)"
  done
done
if diff -r -q "$WORK/set_old" "$WORK/set_new"; then echo "the two trees wrote identical files"; else echo "THE FILES DIFFER"; exit 1; fi
