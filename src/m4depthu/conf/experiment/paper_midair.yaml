# @package _global_
# The paper's recipe on Mid-Air (docs/training.md, "The recipes"), the base of experiment=paper_midair_urho and paper_midair_uz
# (which add the loss). Selected alone it trains with the default loss (urho).
defaults:
  - override /data: midair
  - override /trainer: gpu
  - override /model/scheduler: constant  # the paper's constant rate, with any data=

task_name: paper_midair
tags: [paper, midair]
trainer:
  max_steps: 250000         # the paper; the reference code runs 87 epochs = 252,474 steps
  val_check_interval: 2902  # once per Mid-Air epoch (8,708 windows / batch 3), as the reference
  log_every_n_steps: 100
data:
  num_workers: 8  # image size, batch 3 and windows: data/midair.yaml's (or another data= option's own)
model:
  optimizer:
    lr: 1.0e-4
    eps: 1.0e-7
  picture_every_n_steps: 1200  # the reference's TensorBoard update frequency
