# python eval.py ckpt_path=<checkpoint> [data=midair|kitti|tartanair_winter|midair_foggy|...] \
#     [compare_ckpt_path=<second checkpoint>] [key=value ...]
# Streams the test split of `data` frame by frame through the network rebuilt from the checkpoint
# (its stored configuration: no training overrides to repeat) and the evaluation protocol used
# for validation during training. See docs/evaluation.md.
defaults:
  - _self_
  - data: midair
  - paths: default
  - hydra: default
  - logger: none          # logger=wandb|tensorboard|csv: also send the metrics and pictures there (offline wandb)

task_name: eval
tags: [eval]

ckpt_path: ???            # m4depthu checkpoint (training .ckpt, save_network, converted TF weights)
compare_ckpt_path: null   # optional second checkpoint evaluated on the same frames (U_rho vs U_z)
# Refiner precision (m4depthu.inference.precision): float32 = the exact network; bf16 = the CPU
# deploy path (AMX), int8 = the CPU deploy path without AMX (calibrates on the first 8 frames,
# run in float32), fp16 = CUDA half, auto = bf16 where the CPU has AMX/AVX512-BF16, else int8 on
# x86 with AVX2, else float32 (metrics.json records which). compare_precision (null = precision) applies to
# compare_ckpt_path: compare_ckpt_path=<same file> compare_precision=bf16 measures the deploy
# path's accuracy cost on the same frames.
precision: float32
compare_precision: null
device: auto              # auto (cuda if available) | cpu | cuda | cuda:1 ...
# CPU threads: auto (measured per frame, fewer threads while other processes load the CPUs;
# docs/performance.md "Beside other processes") | N (fixed) | torch (torch's own default).
cpu_threads: auto
# Where the metric states live; null = device. The pooled AuSE keeps 12 bytes per AuSE pixel
# (Mid-Air test: ~3.9 GB), so metrics_device=cpu spares GPU memory on a small card.
metrics_device: null

# Protocol rules: null = those data.kind's frame source declares (depth_is_sparse: KITTI's
# 4th-frame rule; docs/data.md "Adding a dataset"). Set, an override: the rules of the registered
# kind it names, or of the reference's name rule for any other name (KITTI's iff it contains "kitti").
dataset_name: null
protocol: {}              # extra EvaluationProtocol keyword arguments, e.g. {robustmvd_ause: true}

max_frames: null          # stream only the first N frames of the split (quick look); null = all
# The metrics of a constant depth (the scored ground truth's median) on the same frames, beside the
# model's (metrics.json "constant_depth_baseline", a table row): true | false | auto (test streams
# of up to 5000 frames; it reads the split's depth maps twice more).
constant_baseline: auto

# Post-hoc calibration of the uncertainty (docs/metrics.md): fit it on data's *validation* split,
# write <output_dir>/<checkpoint stem>.calibrated.ckpt (eval.py, predict.py, the Predictor and the
# ONNX export apply it), then evaluate the test split before and after.
calibrate: false
calibration:
  method: monotone        # monotone (a strictly increasing map by uncertainty quantile) | scale (one factor)
  bins: 10                # quantile bins of the uncertainty for method=monotone
progress: true            # rich progress bar with ETA

per_frame_metrics: true   # per_frame.csv: the Eigen metrics of every evaluated frame
plots: true               # sparsification(-error) curves, PNG per metric
num_samples: 4            # sample pictures spread over the set (new_traj frames skipped); 0 = none

# The job log is eval.log whichever entry point runs it (eval.py or m4depthu-eval).
hydra:
  job:
    name: eval
  help:  # only eval.py's own options (the shared conf/ also holds train.py's groups)
    app_name: eval.py
    template: |-
      eval.py (console script m4depthu-eval): evaluate checkpoints on a test split with the paper's
      streaming protocol (Table I metrics, AuSE, sparsification plots, sample pictures). docs/evaluation.md

      == Options ==
      ckpt_path=<file>             the checkpoint to evaluate (required)
      compare_ckpt_path=<file>     a second checkpoint on the same frames (e.g. U_rho vs U_z)
      data=<set>                   the test set: midair (default), midair_<climate>, kitti,
                                   tartanair_<scene>, synthetic (conf/data/)
      paths.<set>_root=<folder>    dataset roots (also M4DEPTHU_MIDAIR_ROOT, ..._KITTI_ROOT, ..._TARTANAIR_ROOT)
      device=auto|cpu|cuda|cuda:N  precision=float32|bf16|int8|fp16|auto  compare_precision=...
      cpu_threads=auto|N|torch     CPU threads (auto: adapted to the load, docs/performance.md)
      max_frames=N  num_samples=N  plots=true|false  per_frame_metrics=true|false
      +protocol.<option>=...       EvaluationProtocol options, e.g. +protocol.random_ause=true
      calibrate=true               fit a post-hoc uncertainty calibration on data's validation split,
                                   store it in a checkpoint copy, report the test split before/after
      calibration.method=monotone|scale  calibration.bins=N
      logger=wandb|tensorboard|csv also log the metrics, plots and pictures there (files are always written)

      == Config (every key can be overridden: key=value) ==
      $CONFIG
      Hydra's own options: eval.py --hydra-help
