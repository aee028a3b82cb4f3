# Synthetic Mid-Air-format dataset: generated on first use into ${paths.cache_dir}/synthetic by
# m4depthu.data.synthetic.generate_synthetic_midair, split into <root>/splits/{train,test}_data by
# the Mid-Air split generator (m4depthu.data.midair_splits), then read by the Mid-Air loader.
# 15 flights per climate (sunny, fall): test = traj_0000/0003/0006/0009/0012 (10 flights),
# validation = traj_0001/0004 held out of train_data (4 flights), training = the other 16 flights.
# 16 training flights rather than 8: a short run fits its training flights far better than it
# predicts held-out ones, and twice the scenes improved every validation metric of the two seeds it
# was tried on (chosen on the validation flights; what it reaches over seeds: docs/training.md,
# "The default run over seeds"). Each scene is seeded by its trajectory number, so the first 9
# flights of each climate are those of a trajectories_per_climate: 9 set.
# Read at 64x64 (generated at 128x128): a 64x64 step costs under half of a 128x128 one, and the
# default run's uncertainty ranks errors better than a random ordering (most seeds) within its 800 steps, where a
# run of the same CPU time at 128x128 left it near a random ordering's (docs/training.md, "The
# recipes"; its wall time: README.md, "Default run"). The CPU presets (experiment=cpu_*) read it at
# 64x64 too, for 3000 steps.
# The keys not written here are _base/dataset.yaml's defaults.
defaults:
  - _base/dataset@_here_
  - _self_

kind: midair
root: ${paths.cache_dir}/synthetic
train_split: ${paths.cache_dir}/synthetic/splits/train_data
val_split: ${paths.cache_dir}/synthetic/splits/train_data
val_trajectories: [traj_0001, traj_0004]
test_split: ${paths.cache_dir}/synthetic/splits/test_data
image_size: [64, 64]
num_workers: 0   # on a 2-core CPU, loader workers only compete with the training threads
# Horizontal flips + colour jitter only (docs/training.md, "The recipes"): a short run fits its 8
# training flights far better than it predicts held-out ones, and these two double the data without
# removing the cues a short run learns first; the reference's vertical flips, transposes and colour
# inversion take those cues away.
augmentations: {horizontal_flip: true, color: true}
synthetic:              # keyword arguments of generate_synthetic_midair
  seed: 0               # the synthetic set's generator seed: one fixed data set for every run (not the run's seed)
  resolution: 128
  trajectories_per_climate: 15
# Decoded 64x64 frames kept in memory (MiB per split): the default run reads its 16 training flights
# many times over, and decoding them again each time was most of the loader's time (docs/data.md).
frame_cache_mb: 256
schedule: synthetic  # the training schedule (conf/schedule/synthetic.yaml; train.yaml)
