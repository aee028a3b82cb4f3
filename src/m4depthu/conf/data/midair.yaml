# Mid-Air (training and main test set), 384x384, shipped splits midair/{train,test}_data.
# The keys not written here are _base/dataset.yaml's defaults.
defaults:
  - _base/dataset@_here_
  - _self_

kind: midair
root: ${paths.midair_root}
train_split: midair/train_data
# Validation: whole flights held out of train_data (never the test set, never a flight on both sides):
# the trajectories named in val_trajectories, in every climate (Mid-Air renders each flight in all
# climates of its set): Kite_training 4 x 2 + PLE_training 3 x 2 = 14 trajectories (7,700 frames),
# streamed frame by frame as the test does. The reference validated on KITTI instead (zero-shot):
#   data.val_kind=kitti data.val_root=${paths.kitti_root} data.val_split=kitti-raw-filtered/val_data
#   data.val_image_size=[256,768] data.val_trajectories=null
val_split: midair/train_data
val_trajectories: [traj_0001, traj_0013]
test_split: midair/test_data
image_size: [384, 384]
# augmentations: null = Mid-Air's default (flips, transpose, colour, inversion)
schedule: midair  # the training schedule (conf/schedule/midair.yaml; train.yaml)
