# @package _global_
# python train.py debug=profiler: Lightning's simple profiler; the time of every hook is printed
# at the end of fit and test (on top of debug/default).
defaults:
  - default

trainer:
  profiler: simple
  detect_anomaly: false  # it would be most of what the profiler measures
