# Offline by default: nothing leaves the machine. Sync later with `wandb sync <run folder>`.
# Online: logger.wandb.offline=false (wins over WANDB_MODE=offline), or WANDB_MODE=online in the
# environment; WANDB_MODE=disabled turns wandb off (docs/configuration.md "wandb online or offline").
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  project: m4depthu
  # A single run is named after its task; each job of a multirun after its sweep folder
  # (train/1_loss.beta=0.02), grouped by sweep (config_resolvers.run_name, run_group).
  name: ${m4depthu_run_name:${task_name}}
  group: ${m4depthu_run_group:${task_name}}
  save_dir: ${paths.output_dir}
  offline: ${m4depthu_wandb_offline:}
  log_model: false
  tags: ${tags}
