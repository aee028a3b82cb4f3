# TartanAir unstructured/test_data/seasonsforest_winter (zero-shot test only), 384x512.
# The keys not written here are _base/dataset.yaml's defaults (augmentations: null = TartanAir's
# default, flips + colour).
defaults:
  - _base/dataset@_here_
  - _self_

kind: tartanair
root: ${paths.tartanair_root}
test_split: tartanair/unstructured/test_data/seasonsforest_winter
image_size: [384, 512]
