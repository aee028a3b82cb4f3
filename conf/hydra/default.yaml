run:
  dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}_${hydra.job.override_dirname}  # readable: 0_loss.beta=0.01, ...
job:
  chdir: false
  config:
    override_dirname:
      kv_sep: "="
      item_sep: ","
      exclude_keys: [ckpt_path, trainer.devices, hydra.launcher, data.num_workers]
