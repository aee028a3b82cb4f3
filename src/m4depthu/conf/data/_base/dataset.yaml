# The keys every data option shares, with their common defaults: a data option starts from it with
#   defaults:
#     - _base/dataset@_here_
#     - _self_
# and writes only what differs (kind, root, splits, image size, ...). Not an option itself (it names
# no dataset); the keys are M4DepthDataModule's arguments (docs/data.md, "Adding a dataset").
_target_: m4depthu.data.datamodule.M4DepthDataModule
kind: ???               # a registered dataset kind (m4depthu.data.registry): midair, kitti, tartanair, ...
root: ???               # the dataset root the split CSVs' paths are relative to
train_split: null       # split folders (a path or a shipped name); null = not used
val_split: null
val_kind: null          # null = same kind as training
val_root: null          # null = same root as training
val_image_size: null    # null = image_size (same kind) or the validation dataset's default
val_seq_len: null       # null = stream whole trajectories (the test protocol); 4 = 4-frame windows
val_trajectories: null  # trajectories held out of train_split for validation; null = all of val_split
test_split: null
image_size: null        # [H, W] fed to the network; null = the frame source's default_size
seq_len: 4
db_seq_len: 8
batch_size: 3
global_batch_size: null  # samples per optimizer step over every device; null = batch_size x devices (docs/configuration.md)
num_workers: 4
augment: true
augmentations: null     # null = the frame source's default (its `augmentations`)
seed: ${oc.select:seed,42}  # the run's seed (train.yaml): data order and augmentation draws; 42 in eval.py
split_hint: null        # text appended to a "split folder not found" error (how to get the split)
synthetic: null
pin_memory: false
persistent_workers: false
schedule: null          # the training schedule this set declares (conf/schedule/<name>.yaml); null = schedule/default.yaml
