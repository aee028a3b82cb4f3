# @package _global_
# The longer CPU recipe on the synthetic flights (base of experiment=cpu_urho / cpu_uz; same data,
# budget and seed for both strategies). Deviates from the paper like the default run does
# (peak lr 1e-3, warm-up + cosine decay: docs/training.md), only longer and without augmentation:
# 800 steps of batch 3 at 128x128 (the default run reads the flights at 64x64), 15-30 min on 2 CPU
# cores (docs/training.md), validation every 200 steps.
defaults:
  - override /data: synthetic
  - override /model/scheduler: warmup_cosine

task_name: cpu_synthetic
tags: [cpu, synthetic]
data:
  image_size: [128, 128]
  augment: false  # as these presets were measured (docs/training.md); the default run augments
loss:
  straight_through_clip: false  # as these presets were measured (docs/training.md); the default run turns it on
trainer:
  max_steps: 800
  val_check_interval: 200
  log_every_n_steps: 10
model:
  optimizer:
    lr: 1.0e-3
  scheduler:
    warmup_steps: 30
    final_factor: 0.05
test_baselines: true
