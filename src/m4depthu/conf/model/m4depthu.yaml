defaults:
  - optimizer: keras_adam  # the reference's Keras Adam; model/optimizer=adam for torch.optim.Adam
  # model/scheduler (constant, warmup_cosine) is chosen by the training set's schedule
  # (schedule/<data>.yaml: constant for the paper's sets, warmup_cosine for data=synthetic):
  # model/scheduler=... replaces it.

_target_: m4depthu.training.module.M4DepthULitModule
# The network, built by the module in its loss's uncertainty mode: the loss alone chooses the mode
# (loss=urho: relative, loss=uz: probabilistic), so there is no model.net.uncertainty_mode key.
net:
  _target_: m4depthu.model.M4DepthU
  _partial_: true
  levels: 6
  uncertainty_head_layers: 0  # internal value; the reference CLI's default "1" means 0 here
  use_dinl: true
  use_sncv: true
  use_time_recurrence: true
  normalize_features: true
  subdivide_features: true
  use_level_memory: true
  straight_through_log_clip: false  # training only: gradient through the heads' log clamp (outputs unchanged)
  zero_init_heads: false  # initialisation only: each decoder head's last conv starts at 0 (the reference: He-normal)
# Fine-tuning: start from the network weights of this checkpoint (training checkpoint, save_network
# file, converted TF weights; the same network keys and uncertainty mode) with a fresh optimizer and
# schedule. ckpt_path, not this, resumes a run. null = the network's own initialisation.
init_weights: null
val_dataset_name: ${data.val_kind}  # null = same rules as the test set
test_dataset_name: ${data.kind}
picture_every_n_steps: 500
val_ause_stride: 4  # the test protocol's every-4th-frame AuSE (validation streams whole trajectories); 1 with data.val_seq_len=4
max_consecutive_skipped_steps: 100  # stop a diverged run (non-finite loss/gradients) with a clear error; 0 = never
# Scale model.optimizer.lr with the global batch (data.global_batch_size: samples per optimizer step
# over every device): none | linear (x global / reference) | sqrt (x its square root).
lr_scaling: none
lr_reference_batch_size: 3  # the batch model.optimizer.lr is meant for (the paper's 3)
test_random_ause: ${test_baselines}  # test table: also the AuSE of a random ordering of the same predictions
