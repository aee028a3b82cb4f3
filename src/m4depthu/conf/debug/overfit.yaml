# @package _global_
# python train.py debug=overfit: train again and again on the same 3 batches (Lightning's
# overfit_batches, no shuffling) for 60 steps: the training loss must fall near zero, or the
# model, the loss or the data do not fit together (on top of debug/default).
defaults:
  - default

trainer:
  overfit_batches: 3
  max_steps: 60
  val_check_interval: 30
  detect_anomaly: false  # it makes every step several times slower: debug=default keeps it
