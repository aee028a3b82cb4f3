# @package _global_
# The paper's schedule, chosen by data=midair (train.yaml: schedule follows the data option):
# 250k steps (the reference code runs 87 epochs = 252,474), batch 3 (conf/data/midair.yaml),
# 384x384, validation and AuSE-driven checkpoint selection once per Mid-Air epoch over the whole run,
# at the reference's constant learning rate (model/scheduler=warmup_cosine replaces it).
defaults:
  - /model/scheduler: constant
  - _self_

trainer:
  max_steps: 250000
  val_check_interval: 2902   # 8,708 training windows / batch 3 = one Mid-Air epoch, as the reference
  log_every_n_steps: 100
model:
  picture_every_n_steps: 1200  # the reference's TensorBoard update frequency
