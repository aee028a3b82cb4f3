_target_: m4depthu.training.module.M4DepthULitModule
net:
  _target_: m4depthu.model.M4DepthU
  levels: 6
  uncertainty_mode: ${loss.uncertainty_mode}  # chosen by the loss group: relative (urho) / probabilistic (uz)
  uncertainty_head_layers: 0  # internal value; the reference CLI's default "1" means 0 here
  use_dinl: true
  use_sncv: true
  use_time_recurrence: true
  normalize_features: true
  subdivide_features: true
  use_level_memory: true
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-4
  eps: 1.0e-7  # Keras' default epsilon, as the reference (PyTorch's default is 1e-8)
val_dataset_name: ${data.val_kind}  # null = same rules as the test set
test_dataset_name: ${data.kind}
picture_every_n_steps: 500
val_ause_stride: 1  # validation windows restart every 4 frames; the test protocol keeps the reference's 4
