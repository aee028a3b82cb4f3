# Mid-Air robustness set midair-cloudy (Kite_test/PLE_test, test only). Its CSVs are not shipped: they
# are expected in ${paths.midair_eval_splits}/midair-cloudy and generated from the Mid-Air benchmark
# test data (sensor_records.hdf5) with the command in split_hint.
# Mid-Air's settings (data/midair.yaml) for a test-only set: no training or validation split.
defaults:
  - midair
  - _self_

train_split: null
val_split: null
val_trajectories: null
test_split: ${paths.midair_eval_splits}/midair-cloudy
augmentations: null
split_hint: "generate the robustness splits with: python -m m4depthu.data.midair_splits --eval --root ${paths.midair_root} --out ${paths.midair_eval_splits} (needs Kite_test/PLE_test from https://midair.ulg.ac.be)"
