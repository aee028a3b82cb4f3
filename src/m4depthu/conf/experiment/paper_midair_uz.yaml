# @package _global_
# The paper's M4Depth+U_z baseline run on Mid-Air (docs/training.md): python train.py experiment=paper_midair_uz
defaults:
  - paper_midair
  - override /loss: uz

task_name: paper_midair_uz
tags: [paper, midair, uz]
