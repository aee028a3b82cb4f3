# The reference: a constant learning rate (no schedule).
_target_: m4depthu.training.lr_schedule.constant
_partial_: true
