_target_: lightning.Trainer
default_root_dir: ${paths.output_dir}
accelerator: auto
devices: 1
precision: 32
max_steps: 300
max_epochs: -1
val_check_interval: 100        # optimizer steps between validations
check_val_every_n_epoch: null  # validate on steps, not epochs
log_every_n_steps: 5
num_sanity_val_steps: 0
deterministic: false
enable_progress_bar: true
enable_model_summary: true
# Applied by the LightningModule (it optimises manually, so Lightning's own would refuse them); max_steps,
# val_check_interval and log_every_n_steps count optimizer steps of N batches each (docs/configuration.md).
# data=synthetic's schedule (the default run) sets gradient_clip_val: 10.
gradient_clip_val: null        # e.g. 1.0: clip each step's gradients (after the non-finite check)
gradient_clip_algorithm: null  # norm (null = norm) or value
accumulate_grad_batches: 1     # N batches per optimizer step (data.global_batch_size counts them)
# The data module shards training windows and evaluation trajectories between DDP ranks itself.
use_distributed_sampler: false
# Present so that command-line overrides need no "+" (lightning-hydra-template convention):
fast_dev_run: false            # true or N: N training, validation and test batches, no checkpoints
limit_train_batches: 1.0       # fraction or number of batches per epoch
limit_val_batches: 1.0         # validation streams whole trajectories: N = the first N frames
limit_test_batches: 1.0
