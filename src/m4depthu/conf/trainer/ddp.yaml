# Lightning DDP on every visible GPU (one process per device); trainer.devices=N to choose.
# The global batch is data.batch_size x devices unless data.global_batch_size=N keeps it at N.
defaults:
  - default
strategy: ddp
accelerator: gpu
devices: -1
use_distributed_sampler: false  # the data module shards training windows and test trajectories itself
