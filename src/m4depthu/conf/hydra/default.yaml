# A folder of its own per run: <time>, or <time>_1, <time>_2, ... when another run started in the
# same second (created atomically: m4depthu/run_folders.py).
run:
  dir: ${m4depthu_unique_dir:${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S}}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
  # readable: 0_loss.beta=0.01 (override list cut at 120 characters, '/' replaced; job number first)
  subdir: ${hydra.job.num}_${m4depthu_dirname:${hydra.job.override_dirname}}
job:
  chdir: false
  config:
    override_dirname:
      kv_sep: "="
      item_sep: ","
      exclude_keys: [hparams_search, ckpt_path, compare_ckpt_path, trainer.devices, hydra.launcher, data.num_workers, paths.log_dir, paths.cache_dir, paths.output_dir, paths.midair_root, paths.kitti_root, paths.tartanair_root]
# A multirun's table at its sweep folder (sweep_summary.csv/.md), a row added as each job ends.
callbacks:
  sweep_summary:
    _target_: m4depthu.training.sweep_summary.SweepSummary
  # Claims the run folder and notes what it held, so that a user error removes only what the run created.
  run_folder:
    _target_: m4depthu.run_folders.RecordRunFolder
