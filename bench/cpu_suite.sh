#!/usr/bin/env bash
# Every CPU benchmark of docs/performance.md in one go (about 15 minutes on 2 idle cores):
#
#   bash bench/cpu_suite.sh [trained checkpoint ...]     # from the repository root
#
# Checkpoints (optional) feed the accuracy part of the bf16 deploy bench (eval.py's code on the
# synthetic test set). Run it on an otherwise idle machine: with 2 threads, a second CPU-bound
# process on a 2-core machine slows every frame 25-50x (docs/performance.md, "Machine").
set -eu
PY=${PYTHON:-python}
CKPTS=()
for c in "$@"; do CKPTS+=("$(realpath -e "$c")"); done  # before the cd: paths relative to the caller
cd "$(dirname "$0")"
uptime
"$PY" bench_inference.py --frames 12 --ab --profile --amp                      # -> results/inference_cpu.json
"$PY" bench_inference.py --threads 1 --sizes 384x384 --frames 10 --ab --name inference_cpu_1thread
"$PY" bench_deploy_bf16.py --frames 10 ${CKPTS[@]+--checkpoints "${CKPTS[@]}"}  # -> results/deploy_bf16.json
"$PY" bench_deploy_bf16.py --threads 1 --frames 8 --skip-accuracy --name deploy_bf16_1thread
"$PY" bench_training.py --iterations 3 --warmup 1 --ab                          # -> results/training_cpu.json
"$PY" bench_training.py --threads 1 --batches 1 --iterations 3 --warmup 1 --ab --name training_cpu_1thread
uptime
