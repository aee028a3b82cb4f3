# Dataset roots (CSV paths are relative to them). Override with the environment variables or on
# the command line (paths.midair_root=/data/midair). See docs/data.md for the expected layouts.
midair_root: ${oc.env:M4DEPTHU_MIDAIR_ROOT,data/midair}
kitti_root: ${oc.env:M4DEPTHU_KITTI_ROOT,data/kitti-raw}
tartanair_root: ${oc.env:M4DEPTHU_TARTANAIR_ROOT,data/tartanair}
# Mid-Air robustness split CSVs (midair-<climate>/), made by `python -m m4depthu.data.midair_splits --eval`.
midair_eval_splits: ${oc.env:M4DEPTHU_MIDAIR_EVAL_SPLITS,data/midair-eval}
# Robust MVD KITTI key-frame CSVs (context<N>_stride<S>/), made by `python -m m4depthu.data.kitti_rmvd_splits`.
kitti_rmvd_splits: ${oc.env:M4DEPTHU_KITTI_RMVD_SPLITS,data/kitti-raw-rmvd}
# Generated data (synthetic dataset) and other caches.
cache_dir: ${oc.env:M4DEPTHU_CACHE_DIR,data_cache}
# Where runs write (Hydra run folders: outputs/<task>/runs/<time>, sweeps outputs/<task>/multiruns/<time>/<overrides>).
log_dir: ${oc.env:M4DEPTHU_OUTPUTS,outputs}
# This run's folder (set by Hydra; tests set it explicitly).
output_dir: ${hydra:runtime.output_dir}
