# @package _global_
# The default run's recipe (data=synthetic: 64x64, 2 CPU cores, about 10 minutes measured: docs/training.md). It
# deviates from the paper's on purpose, each change measured in docs/training.md ("Why it learns slowly"):
# peak lr 2e-3 with a 30-step warm-up and a cosine decay (the paper: 1e-4 constant) and horizontal
# flips + colour only (data/synthetic.yaml: vertical flips/transposes/colour inversion kept 300 steps
# from learning).
# 800 steps at 64x64 with peak lr 2e-3: on 3 seeds better depth and all three AuSE below 0.8x a random
# ordering's, where 1200 steps at lr 1e-3 (1.5x the time) left seed 1's AuSE_Delta at 0.85x and
# 700 steps left two seeds' at 0.84-0.85x. Validation every 400 steps: it never changes the weights.
# The warm-up and cosine decay are model/scheduler=warmup_cosine, chosen here (30 warm-up steps, decay
# to 0.05x over trainer.max_steps: that option's own values); model/scheduler=constant replaces it.
defaults:
  - /model/scheduler: warmup_cosine
  - _self_

trainer:
  max_steps: 800
  val_check_interval: 400
  log_every_n_steps: 5
loss:
  # Straight-through gradient of the depth clip: with the reference's hard clip, 1 of 3 seeds of the
  # 64x64 recipe started beyond 200 m almost everywhere and never left (docs/training.md).
  straight_through_clip: true
model:
  optimizer:
    lr: 2.0e-3
  picture_every_n_steps: 500
callbacks:
  model_checkpoint:
    # AbsRel + AuSE(AbsRel): by AuSE alone a 300-step run kept its step-100 checkpoint, whose depth
    # was worse than step 300's on validation and test (docs/training.md). The paper presets keep AuSE.
    monitor: val/AbsRel_plus_AuSE
    filename: "step{step:07d}-absrel_plus_ause{val/AbsRel_plus_AuSE:.4f}"  # the file name shows the monitored value
test_baselines: true  # the test table shows the untrained network and random-uncertainty AuSE beside it
