# Validation every trainer.val_check_interval steps; keep the best checkpoints by the monitored
# metric (default: the pooled AuSE on AbsRel of the validation set, lower is better) and last.ckpt.
# Lightning's ModelCheckpoint whose selection a resumed run (ckpt_path=auto) keeps, and which removes
# the temporary files an interrupted save left (m4depthu/training/checkpoint_callback.py).
model_checkpoint:
  _target_: m4depthu.training.checkpoint_callback.RunCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "step{step:07d}-ause{val/AuSE_AbsRel:.4f}"
  auto_insert_metric_name: false
  monitor: val/AuSE_AbsRel
  mode: min
  save_top_k: 3
  save_last: true
  save_on_train_epoch_end: false
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
  leave: true
model_summary:  # Lightning's rich summary without its FLOPs count of 0 (no example input)
  _target_: m4depthu.training.model_summary.ModelSummary
  max_depth: 1
