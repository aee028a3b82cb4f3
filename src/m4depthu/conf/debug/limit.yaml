# @package _global_
# python train.py debug=limit: a few batches of everything: 3 epochs of 5 training batches (15
# steps), 16 validation and 16 test frames, the fewest whose AuSE is scored at 64x64 (every 4th
# frame; 8 frames read inf) (on top of debug/default).
defaults:
  - default

trainer:
  max_steps: 15
  limit_train_batches: 5
  val_check_interval: 5
  limit_val_batches: 16
  limit_test_batches: 16
  detect_anomaly: false  # it makes every step several times slower: debug=default keeps it
