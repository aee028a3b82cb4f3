# @package _global_
# The schedule of a training set that has no schedule/<data>.yaml of its own (train.yaml picks this
# one then; data=kitti, for instance): the reference's constant learning rate, trainer.* as
# trainer/default.yaml sets them. model/scheduler=warmup_cosine replaces the scheduler.
defaults:
  - /model/scheduler: constant
