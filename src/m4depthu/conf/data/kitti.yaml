# KITTI raw + annotated depth (kitti-raw-filtered splits), 256x768, sparse ground truth.
# Zero-shot test (test_data, 612 4-frame sequences); val_data is the reference's validation set.
# Its 30 drives all appear in train_data too (11,242 of its 12,413 frames are training frames), so
# for training on KITTI six whole drives are held out: left out of train_data, validated in val_data.
# The keys not written here are _base/dataset.yaml's defaults (augmentations: null = KITTI's
# default, colour without inversion; val_seq_len: null = the CSVs' own 4-frame sequences, streamed).
defaults:
  - _base/dataset@_here_
  - _self_

kind: kitti
root: ${paths.kitti_root}
train_split: kitti-raw-filtered/train_data
val_split: kitti-raw-filtered/val_data
val_trajectories:        # every 5th val_data drive in sorted order
  [2011_09_26_drive_0001_sync, 2011_09_26_drive_0018_sync, 2011_09_26_drive_0035_sync,
   2011_09_26_drive_0070_sync, 2011_09_26_drive_0104_sync, 2011_09_30_drive_0028_sync]
test_split: kitti-raw-filtered/test_data
image_size: [256, 768]
db_seq_len: 4           # each CSV is a list of independent 4-frame sequences
