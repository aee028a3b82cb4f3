# @package _global_
# The paper's M4Depth+U_rho run on Mid-Air (docs/training.md): python train.py experiment=paper_midair_urho
defaults:
  - paper_midair
  - override /loss: urho

task_name: paper_midair_urho
tags: [paper, midair, urho]
