# @package _global_
# python train.py debug=fdr: Lightning's fast_dev_run through every hook, no logging and no best
# checkpoint (on top of debug/default). 5 batches rather than 1 (true): validation and test stream
# flights frame by frame, the first frame of a flight has no estimate and the AuSE takes every
# 4th frame.
defaults:
  - default

trainer:
  fast_dev_run: 5
