# @package _global_
# M4Depth+U_rho, the longer CPU recipe (experiment/cpu_synthetic.yaml): python train.py experiment=cpu_urho
defaults:
  - cpu_synthetic
  - override /loss: urho

task_name: cpu_urho
tags: [cpu, synthetic, urho]
