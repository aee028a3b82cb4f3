# @package _global_
# M4Depth+U_z, the longer CPU recipe (experiment/cpu_synthetic.yaml): python train.py experiment=cpu_uz
defaults:
  - cpu_synthetic
  - override /loss: uz

task_name: cpu_uz
tags: [cpu, synthetic, uz]
