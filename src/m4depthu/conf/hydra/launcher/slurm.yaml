# SLURM through hydra-submitit-launcher: one job per sweep point.
#   python train.py -m hydra/launcher=slurm trainer=gpu loss.beta=0.01,0.02,0.05
# For multi-GPU DDP jobs: trainer=ddp trainer.devices=4 hydra.launcher.gpus_per_node=4 hydra.launcher.tasks_per_node=4
defaults:
  - submitit_slurm

timeout_min: 1440
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32
partition: null
name: ${task_name}
