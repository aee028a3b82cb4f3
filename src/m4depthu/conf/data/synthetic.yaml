# Synthetic Mid-Air-format dataset: generated on first use into ${paths.cache_dir}/synthetic by
# m4depthu.data.synthetic.generate_synthetic_midair, split into <root>/splits/{train,test}_data by
# the Mid-Air split generator (m4depthu.data.midair_splits), then read by the Mid-Air loader.
# 9 flights per climate (sunny, fall): test = traj_0000/0003/0006 (6 flights), validation =
# traj_0001/0004 held out of train_data (4 flights), training = the other 8 flights.
# Read at 64x64 (generated at 128x128): the default run learns an informative uncertainty in
# 800 steps at 64x64 in about 10 CPU minutes (8.5-9.7 measured from an empty cache, 10.3-11.2 in
# slower hours of the same shared VM), where 300 steps at 128x128 did not (docs/training.md). The CPU presets (experiment=cpu_*) read it at 64x64 too, for 3000 steps.
_target_: m4depthu.data.datamodule.M4DepthDataModule
kind: midair
root: ${paths.cache_dir}/synthetic
train_split: ${paths.cache_dir}/synthetic/splits/train_data
val_split: ${paths.cache_dir}/synthetic/splits/train_data
val_kind: null
val_root: null
val_image_size: null
val_seq_len: null
val_trajectories: [traj_0001, traj_0004]
test_split: ${paths.cache_dir}/synthetic/splits/test_data
image_size: [64, 64]
seq_len: 4
db_seq_len: 8
batch_size: 3
global_batch_size: null  # samples per optimizer step over every device; null = batch_size x devices (docs/configuration.md)
num_workers: 0   # on a 2-core CPU, loader workers only compete with the training threads
# Horizontal flips + colour jitter only (docs/training.md "Augmentation that keeps the cues"): the
# 8 training flights are fitted far better than the held-out ones are predicted (AbsRel by position,
# 1200-step recipe: training flights 0.13-0.28, validation flights 0.27-0.82), and these two double the data without removing
# the cues a short run learns first. The reference's vertical flips, transposes and colour
# inversion kept a 300-step run from learning.
augment: true
augmentations: {horizontal_flip: true, color: true}
seed: ${oc.select:seed,42}  # the run's seed (train.yaml): data order and augmentation draws; 42 in eval.py
split_hint: null
synthetic:              # keyword arguments of generate_synthetic_midair
  seed: 0               # the synthetic set's generator seed: one fixed data set for every run (not the run's seed)
  resolution: 128
  trajectories_per_climate: 9
pin_memory: false
# Decoded 64x64 frames kept in memory (MiB per split): the 8 training flights (~31 MB) are read ~44
# times in 800 steps, and decoding was 18 of the loader's 29 ms per batch (docs/data.md).
frame_cache_mb: 256
persistent_workers: false
