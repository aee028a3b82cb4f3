#!/usr/bin/env bash
# One-shot GPU performance check, prepared for when a GPU machine is lent (status: not run yet).
#
#   bash bench/gpu_prepare.sh          # here, once: .gpu_site/ (hydra, omegaconf) to carry
#   bash bench/gpu_check.sh            # there, from the repository root; results in $OUT (or bench/results)
#
# Needs torch with CUDA and the project's dependencies (onnx* not needed). Runs the same benches as on CPU, on CUDA: bench_common times with CUDA events after a
# synchronisation, memory is torch.cuda.max_memory_allocated, and each bench also runs its AMP
# variant (fp16 autocast; GradScaler for training). Budget: about 8 minutes on one H100; every
# step has its own timeout so that one slow step cannot eat the rest. Nothing here asserts speed;
# the golden tests are CPU tests and are not rerun here.
set -u
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
if [ -x /work/venv/bin/python ] && [ -z "${PYTHON:-}" ]; then PY=/work/venv/bin/python; fi
# Without an installed package (a bare device machine), import it from the source tree.
export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}"
# Pure-Python packages the GPU image lacks (hydra, omegaconf), brought by bench/gpu_prepare.sh.
if [ -d .gpu_site ]; then export PYTHONPATH="$PWD/.gpu_site:$PYTHONPATH"; fi
export PYTHONUNBUFFERED=1
RESULTS=${BENCH_RESULTS_DIR:-bench/results}  # each bench writes <suite>--<machine>.json there
export BENCH_RESULTS_DIR=$RESULTS
mkdir -p "$RESULTS"
LOG="$RESULTS/gpu_check.log"
: > "$LOG"
run() {  # run <timeout seconds> <command...>: log it, never abort the script
  local limit=$1; shift
  echo "== $(date -u +%FT%TZ) $*" | tee -a "$LOG"
  timeout "$limit" "$@" 2>&1 | tee -a "$LOG"
  echo "== rc=${PIPESTATUS[0]}" | tee -a "$LOG"
}

run 30 nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,driver_version --format=csv
run 30 "$PY" -c "import torch; print(torch.__version__, torch.version.cuda, torch.cuda.is_available(), torch.cuda.get_device_name(0))"
# Streaming inference, batch 1, the three sizes, float32 and AMP (fp16), 30 timed frames each.
run 150 "$PY" bench/bench_inference.py --device cuda --amp --frames 30 --profile --name inference_cuda
# CUDA graphs of the streaming step (m4depthu.model.graphed_step) against the eager step: equality and ms/frame.
run 120 "$PY" bench/bench_graphed_step.py --device cuda --size 384x384 --frames 60 --rounds 3 --name graphed_step_cuda
# Deploy path: fp16 refiners (m4depthu.inference.precision) against float32, interleaved.
run 90 "$PY" bench/bench_deploy_bf16.py --device cuda --precision fp16 --skip-accuracy --frames 30 --name deploy_fp16_cuda
# Training step, seq 4, batch 1 and 3 at 384x384, float32 and AMP.
run 200 "$PY" bench/bench_training.py --device cuda --amp --iterations 5 --warmup 2 --name training_cuda
# Larger training batches (where the GPU is meant to be used): memory and throughput.
run 120 "$PY" bench/bench_training.py --device cuda --amp --batches 8 --iterations 3 --warmup 1 --name training_cuda_b8

if [ -n "${OUT:-}" ]; then cp "$RESULTS"/*cuda*--*.json "$LOG" "$OUT"/ 2>/dev/null; fi
echo "done: $RESULTS/*cuda*--<machine>.json (inference, graphed_step, deploy_fp16, training, training_b8) and gpu_check.log"
