# @package _global_
# python train.py debug=fdr: Lightning's fast_dev_run through every hook, no logging and no best
# checkpoint (on top of debug/default). 5 batches rather than 1 (true): validation and test stream
# flights frame by frame and the first frame of a flight has no estimate, so 1 would score nothing.
# The AuSE (every 4th frame, at least 999 pixels) reads inf this short: debug=limit scores it.
defaults:
  - default

trainer:
  fast_dev_run: 5
