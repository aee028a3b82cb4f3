# Linear warm-up, then cosine decay to final_factor x the peak rate at the last step: for short
# CPU runs (not the paper's recipe). model/scheduler=warmup_cosine
_target_: m4depthu.training.lr_schedule.warmup_cosine
_partial_: true
warmup_steps: 30
total_steps: ${trainer.max_steps}
final_factor: 0.05
