# @package _global_
# The default run's recipe (data=synthetic: 64x64 on a 2-core CPU; its wall time per CPU kind:
# README.md, "Default run"). It deviates from the paper's on purpose, so that a short CPU run learns
# depth and an uncertainty that ranks errors (why each change: docs/training.md, "The recipes"): 800 steps
# at a peak lr of 2e-3 with a 30-step warm-up and a cosine decay (the paper: 1e-4 constant), each
# step's gradient norm clipped to 10, zero-initialised decoder heads, and horizontal flips + colour
# only (data/synthetic.yaml). What it reaches over seeds: docs/training.md,
# "The default run over seeds". Validation every 400 steps: how often a run validates never changes
# its weights, only the candidate checkpoints.
# The warm-up and cosine decay are model/scheduler=warmup_cosine, chosen here (30 warm-up steps, decay
# to 0.05x over trainer.max_steps: that option's own values); model/scheduler=constant replaces it.
defaults:
  - /model/scheduler: warmup_cosine
  - _self_

trainer:
  max_steps: 800
  val_check_interval: 400
  log_every_n_steps: 5
  # Each step's gradient norm clipped to 10 (the one value tried): at the peak lr a spike of the
  # loss could push a decoder level past its clamp for good (docs/training.md, "The recipes").
  gradient_clip_val: 10.0
loss:
  # Straight-through gradient of the depth clip: with the reference's hard clip a run that starts
  # predicting beyond 200 m almost everywhere gets no depth gradient there and never leaves
  # (docs/training.md, "The recipes"). The loss value is unchanged.
  straight_through_clip: true
model:
  optimizer:
    lr: 2.0e-3
  net:
    # Each decoder head's last conv starts at zero: every seed's untrained network then predicts the
    # same parallax, where the reference's He-normal start left some seeds' finest levels far from
    # the scene and pushed past the heads' clamp within 20 steps (docs/training.md, "The recipes").
    zero_init_heads: true
  picture_every_n_steps: 500
callbacks:
  model_checkpoint:
    # AbsRel + AuSE(AbsRel): by AuSE alone a short run can keep an early checkpoint whose depth is
    # worse, since a better ranking of worse depths lowers the AuSE (docs/training.md). The paper
    # presets keep AuSE.
    monitor: val/AbsRel_plus_AuSE
    filename: "step{step:07d}-absrel_plus_ause{val/AbsRel_plus_AuSE:.4f}"  # the file name shows the monitored value
test_baselines: true  # the test table shows the untrained network and random-uncertainty AuSE beside it
