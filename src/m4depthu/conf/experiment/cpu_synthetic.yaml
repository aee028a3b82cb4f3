# @package _global_
# The longer CPU recipe on the synthetic flights (base of experiment=cpu_urho / cpu_uz; same data,
# budget and seed for both strategies, so that the two uncertainty strategies can be compared): the
# default run's recipe (data/synthetic.yaml and schedule/synthetic.yaml: 64x64, horizontal flips +
# colour, straight-through depth clip, warm-up and cosine decay; why each deviates from the paper:
# docs/training.md, "The recipes") for 3000 steps of batch 3 at a lower peak lr, 1e-3, with
# validation every 300 steps. What the presets reach: docs/training.md, "CPU presets".
defaults:
  - override /data: synthetic
  - override /model/scheduler: warmup_cosine  # the recipe's warm-up and cosine decay, with any data=

task_name: cpu_synthetic
tags: [cpu, synthetic]
trainer:
  max_steps: 3000
  val_check_interval: 300
  log_every_n_steps: 10
  gradient_clip_val: null  # no clipping, as measured (the default run's clip: schedule/synthetic.yaml)
model:
  optimizer:
    lr: 1.0e-3
  net:
    # The reference's initialisation: the presets' figures were measured with it, and the default
    # run's zero-initialised heads and gradient clip (schedule/synthetic.yaml) have not been tried
    # at 3,000 steps.
    zero_init_heads: false
test_baselines: true
