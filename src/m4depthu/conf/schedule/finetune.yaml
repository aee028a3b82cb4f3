# @package _global_
# Fine-tuning on a real recording (data=tum_rgbd declares it; experiment=finetune adds the rest of
# the recipe): a short warm-up and cosine decay from a peak lr, each step's gradient norm clipped to
# 10, validation every 100 steps, the checkpoint kept by validation AbsRel + AuSE(AbsRel) as the
# default run's. The values are chosen on the validation part of real public recordings
# (docs/data.md, "Your own recording", with the curve and the machine).
defaults:
  - /model/scheduler: warmup_cosine
  - _self_

trainer:
  max_steps: 400
  val_check_interval: 100
  log_every_n_steps: 5
  gradient_clip_val: 10.0
model:
  optimizer:
    lr: 5.0e-4
  picture_every_n_steps: 200
  val_ause_stride: 1  # a recording's validation part is short: every frame feeds the AuSE
loss:
  straight_through_clip: true
callbacks:
  model_checkpoint:
    monitor: val/AbsRel_plus_AuSE
    filename: "step{step:07d}-absrel_plus_ause{val/AbsRel_plus_AuSE:.4f}"
test_baselines: true  # the test table shows the weights the run started from beside the fine-tuned model
constant_baseline: true  # and a constant depth at the test part's median
