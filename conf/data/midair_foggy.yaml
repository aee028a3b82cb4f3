# Mid-Air robustness set midair-foggy (Kite_test/PLE_test, test only). Its CSVs are not shipped: they
# are expected in ${paths.midair_eval_splits}/midair-foggy and generated from the Mid-Air benchmark
# test data (sensor_records.hdf5) with the command in split_hint.
_target_: m4depthu.data.datamodule.M4DepthDataModule
kind: midair
root: ${paths.midair_root}
train_split: null
val_split: null
val_kind: null
val_root: null
val_image_size: null
val_seq_len: null
val_trajectories: null
test_split: ${paths.midair_eval_splits}/midair-foggy
image_size: [384, 384]
seq_len: 4
db_seq_len: 8
batch_size: 3
num_workers: 4
augment: true
augmentations: null
seed: 42
split_hint: "generate the robustness splits with: python -m m4depthu.data.midair_splits --eval --root ${paths.midair_root} --out ${paths.midair_eval_splits} (needs Kite_test/PLE_test from https://midair.ulg.ac.be)"
synthetic: null
pin_memory: false
persistent_workers: false
