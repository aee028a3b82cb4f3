#!/usr/bin/env bash
# Every CPU benchmark of docs/performance.md in one go (bench/README.md: what each answers, how they
# measure, where results go; about 25 minutes on 2 idle cores):
#
#   bash bench/cpu_suite.sh [trained checkpoint ...]     # from the repository root
#
# Each bench writes bench/results/<suite>--<machine>.json ($BENCH_RESULTS_DIR overrides the folder).
# Checkpoints (optional) feed the accuracy part of the bf16 and int8 deploy benches (eval.py's code on the
# synthetic test set). Run it on an otherwise idle machine: with 2 threads, a second CPU-bound
# process on a 2-core machine slows every frame many times over (docs/performance.md, "Machine").
set -eu
PY=${PYTHON:-python}
CKPTS=()
for c in "$@"; do CKPTS+=("$(realpath -e "$c")"); done  # before the cd: paths relative to the caller
cd "$(dirname "$0")"
uptime
"$PY" bench_inference.py --frames 12 --ab --profile --amp                      # -> results/inference_cpu--<machine>.json
"$PY" bench_inference.py --threads 1 --sizes 384x384 --frames 10 --ab --name inference_cpu_1thread
"$PY" bench_deploy_bf16.py --frames 10 ${CKPTS[@]+--checkpoints "${CKPTS[@]}"}  # -> results/deploy_bf16--<machine>.json
"$PY" bench_deploy_bf16.py --threads 1 --frames 8 --skip-accuracy --name deploy_bf16_1thread
"$PY" bench_deploy_bf16.py --precision int8 --sizes 384x384 256x768 --frames 10 ${CKPTS[@]+--checkpoints "${CKPTS[@]}"} --name deploy_int8
for isa in AVX512_CORE_VNNI AVX2_VNNI AVX2; do  # CPUs without AMX, as oneDNN capped to their ISA
  ONEDNN_MAX_CPU_ISA=$isa "$PY" bench_deploy_bf16.py --precision int8 --skip-accuracy --sizes 384x384 --frames 10 --name "deploy_int8_isa_$isa"
done
"$PY" int8_kernel_probe.py   # which int8 scheme this CPU's oneDNN kernel computes exactly
for c in ${CKPTS[@]+"${CKPTS[@]}"}; do  # int8 against float32 depth, pixel by pixel, on the validation flights
  "$PY" int8_depth_agreement.py --checkpoint "$c" --name "int8_depth_agreement_$(basename "$c" .ckpt)"
done
for isa in ALL AVX512_CORE_VNNI AVX2_VNNI AVX2; do  # how far int8 could go with quantisation free
  ONEDNN_MAX_CPU_ISA=$isa "$PY" bench_int8_bound.py --rounds 6 --name "int8_bound_isa_$isa"
done
"$PY" bench_training.py --iterations 3 --warmup 1 --ab                          # -> results/training_cpu--<machine>.json
"$PY" bench_training_conv_bound.py --rounds 5 --name training_conv_bound_384      # the step's convolutions alone
"$PY" bench_training.py --threads 1 --batches 1 --iterations 3 --warmup 1 --ab --name training_cpu_1thread
uptime
