# @package _global_
# Fine-tune a trained network on your own recording (docs/data.md, "Your own recording"):
#   python train.py experiment=finetune data.root=<recording> data.intrinsics=[fx,fy,cx,cy] \
#       model.init_weights=<checkpoint>
# data=tum_rgbd and its schedule (schedule/finetune.yaml: steps, lr, validation) plus the image size,
# frame spacing and augmentation of the recipe chosen on the validation part of real recordings.
# The run ends with the test part's metrics of the best checkpoint beside those of the weights it
# started from and of a constant depth, and writes a checkpoint calibrated on the validation part.
defaults:
  - override /data: tum_rgbd

task_name: finetune
tags: [finetune, real]
model:
  init_weights: ???  # the checkpoint to start from (e.g. the default run's best .ckpt)
data:
  image_size: [128, 192]
  # Frames 2 cm apart (the camera centres of consecutive frames), the rule started again at each of
  # the first 4 training frames: chosen on the validation parts of two real recordings against every
  # 4th frame (docs/data.md, "What fine-tuning reaches on public recordings").
  min_baseline: 0.02
  train_offsets: 4
  augmentations: {horizontal_flip: true, color: true}
calibrate: true
