# Synthetic Mid-Air-format dataset: generated on first use into ${paths.cache_dir}/synthetic by
# m4depthu.data.synthetic.generate_synthetic_midair, split into <root>/splits/{train,test}_data by
# the Mid-Air split generator (m4depthu.data.midair_splits), then read by the Mid-Air loader.
# 128x128 so that CPU training takes minutes.
_target_: m4depthu.data.datamodule.M4DepthDataModule
kind: midair
root: ${paths.cache_dir}/synthetic
train_split: ${paths.cache_dir}/synthetic/splits/train_data
val_split: ${paths.cache_dir}/synthetic/splits/test_data
val_kind: null
val_root: null
val_image_size: null
val_seq_len: 4
test_split: ${paths.cache_dir}/synthetic/splits/test_data
image_size: [128, 128]
seq_len: 4
db_seq_len: 8
batch_size: 3
num_workers: 0   # on a 2-core CPU, loader workers only compete with the training threads
augment: true
augmentations: null
seed: 42
split_hint: null
synthetic:              # keyword arguments of generate_synthetic_midair
  seed: 0
  resolution: 128
pin_memory: false
persistent_workers: false
