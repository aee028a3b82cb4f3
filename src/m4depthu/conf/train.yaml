# python train.py [group=option ...] [key=value ...]
# Default: the embedded synthetic Mid-Air-format set, on CPU, a short run, then a test table
# (its wall time per CPU kind: README.md, "Default run").
defaults:
  - _self_
  - data: synthetic
  - model: m4depthu
  - loss: urho
  - callbacks: default
  - logger: wandb
  - trainer: default
  - paths: default
  - hydra: default
  # Each training set declares its schedule (learning-rate scheduler, steps, validation cadence) in
  # its data option's `schedule` key: schedule/<that>.yaml (data=midair: the paper's 250k steps at a
  # constant rate; data=synthetic: a short CPU run with warmup_cosine; data=tum_rgbd: the fine-tuning
  # recipe). A data option that declares none trains with schedule/default.yaml, and train.py says so.
  # A schedule chooses model/scheduler in its defaults; schedule=..., model/scheduler=... and trainer.* win.
  - schedule: ${m4depthu_data_schedule:${data}}
  - extras: default
  - experiment: null
  # Options of a search (lightning-hydra-template): python train.py hparams_search=beta_optuna
  - hparams_search: null
  # Last, so that it wins: python train.py debug=fdr (also default, overfit, limit, profiler)
  - debug: null

task_name: train
seed: 42
# Resume: a checkpoint path, "auto" (the newest last.ckpt under this task's outputs), or null.
ckpt_path: null
# Linux/glibc: keep freed host memory in the process instead of returning it to the kernel after
# every step, so that a CPU step does not fault its working set back in: faster steps for a larger
# peak RSS (docs/performance.md, "Host memory kept in the process"). Applied only when training on
# the CPU: GPU runs leave the allocator alone, since host memory is not their cost.
keep_freed_memory: true
# CPU threads of CPU training: auto (each step timed, fewer threads while other processes load the
# CPUs; docs/performance.md "Beside other processes") | N (fixed) | torch (torch's own default).
cpu_threads: auto
# After training, evaluate the best checkpoint (by the monitored validation metric) on data's test split.
test: true
# Also test the untrained network of this seed and report the AuSE of a random ordering of each
# model's predictions (set per data set by schedule/<data>.yaml: on for the synthetic default).
test_baselines: false
# Also report a constant depth (the test split's median) on the same test frames (schedule/finetune.yaml: on).
constant_baseline: false
# After the test, fit a post-hoc calibration of the best checkpoint's uncertainty on the validation
# split, write <best>.calibrated.ckpt beside it and test it too (experiment=finetune: on; docs/metrics.md).
calibrate: false
calibration:
  method: monotone        # monotone | scale (as eval.py's)
  bins: 10
tags: [dev]

# The job log is train.log whichever entry point runs it (train.py or m4depthu-train).
hydra:
  job:
    name: train
