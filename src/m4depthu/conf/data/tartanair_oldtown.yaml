# TartanAir urban/test_data/oldtown (zero-shot test only), 384x512.
# The settings of every TartanAir option are tartanair_winter's; only the test scene differs.
defaults:
  - tartanair_winter
  - _self_

test_split: tartanair/urban/test_data/oldtown
