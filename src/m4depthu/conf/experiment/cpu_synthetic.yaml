# @package _global_
# The longer CPU recipe on the synthetic flights (base of experiment=cpu_urho / cpu_uz; same data,
# budget and seed for both strategies): the default run's recipe (data/synthetic.yaml and
# schedule/synthetic.yaml: 64x64, horizontal flips + colour, straight-through depth clip, warm-up and
# cosine decay; each deviation from the paper measured in docs/training.md) with the peak lr it was
# measured with, 1e-3 (the 800-step default now peaks at 2e-3), for 3000 steps of batch 3,
# validation every 300 steps.
# Until 2026-12-15 these presets read the flights at 128x128 without augmentation for 800 steps
# (about the same CPU time): U_rho's depth stayed at AbsRel 0.40-0.49 (docs/training.md, history).
defaults:
  - override /data: synthetic
  - override /model/scheduler: warmup_cosine  # the recipe's warm-up and cosine decay, with any data=

task_name: cpu_synthetic
tags: [cpu, synthetic]
trainer:
  max_steps: 3000
  val_check_interval: 300
  log_every_n_steps: 10
model:
  optimizer:
    lr: 1.0e-3
test_baselines: true
