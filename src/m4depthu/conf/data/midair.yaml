# Mid-Air (training and main test set), 384x384, shipped splits midair/{train,test}_data.
_target_: m4depthu.data.datamodule.M4DepthDataModule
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
val_kind: null          # null = same kind as training
val_root: null          # null = same root as training
val_image_size: null    # null = image_size (same kind) or the validation dataset's default
val_seq_len: null       # null = stream whole trajectories (the test protocol); 4 = 4-frame windows
val_trajectories: [traj_0001, traj_0013]
test_split: midair/test_data
image_size: [384, 384]
seq_len: 4
db_seq_len: 8
batch_size: 3
global_batch_size: null  # samples per optimizer step over every device; null = batch_size x devices (docs/configuration.md)
num_workers: 4
augment: true
augmentations: null     # null = per-dataset default (Mid-Air: flips, transpose, colour, inversion)
seed: ${oc.select:seed,42}  # the run's seed (train.yaml): data order and augmentation draws; 42 in eval.py
split_hint: null
synthetic: null
pin_memory: false
persistent_workers: false
