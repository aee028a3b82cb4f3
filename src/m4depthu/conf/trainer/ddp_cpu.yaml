# DDP on CPU processes (gloo), for tests and debugging.
defaults:
  - default
strategy: ddp_spawn
accelerator: cpu
devices: 2
use_distributed_sampler: false
