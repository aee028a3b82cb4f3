# TartanAir unstructured/test_data/seasonsforest_winter (zero-shot test only), 384x512.
_target_: m4depthu.data.datamodule.M4DepthDataModule
kind: tartanair
root: ${paths.tartanair_root}
train_split: null
val_split: null
val_kind: null
val_root: null
val_image_size: null
val_seq_len: null
val_trajectories: null
test_split: tartanair/unstructured/test_data/seasonsforest_winter
image_size: [384, 512]
seq_len: 4
db_seq_len: 8
batch_size: 3
global_batch_size: null  # samples per optimizer step over every device; null = batch_size x devices (docs/configuration.md)
num_workers: 4
augment: true
augmentations: null     # null = TartanAir default (flips + colour)
seed: ${oc.select:seed,42}  # the run's seed (train.yaml): data order and augmentation draws; 42 in eval.py
split_hint: null
synthetic: null
pin_memory: false
persistent_workers: false
