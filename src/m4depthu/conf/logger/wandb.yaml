# Offline by default: nothing leaves the machine. Sync later with `wandb sync <run folder>`.
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  project: m4depthu
  name: ${task_name}
  save_dir: ${paths.output_dir}
  offline: true
  log_model: false
  tags: ${tags}
