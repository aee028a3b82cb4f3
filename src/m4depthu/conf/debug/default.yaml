# @package _global_
# python train.py debug=default: a short run to debug with (lightning-hydra-template's debug/): on
# the CPU in this process, no loader workers, autograd anomaly detection (a NaN raises where it is
# made instead of being skipped), no logger, 10 steps with a validation on the first frames at
# steps 5 and 10, under its own task folder outputs/debug/. fdr, overfit, limit and profiler start
# from it; any key can still be overridden: python train.py debug=default logger=csv trainer.max_steps=20
defaults:
  - override /logger: none
  - override /trainer: cpu  # trainer=ddp_cpu, gpu, ... on the command line still wins

task_name: debug
tags: [debug]
test_baselines: false
trainer:
  max_steps: 10
  max_epochs: -1
  val_check_interval: 5
  limit_val_batches: 16   # validation streams whole flights: its first 16 frames
  limit_test_batches: 16
  detect_anomaly: true
data:
  num_workers: 0
  persistent_workers: false
  pin_memory: false
