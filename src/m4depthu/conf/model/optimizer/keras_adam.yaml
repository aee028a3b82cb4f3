# The reference's optimiser: Keras Adam (epsilon outside the bias correction; docs/training.md).
# lr 1e-4 constant, betas 0.9 / 0.999, epsilon 1e-7; no schedule, decay or clipping.
_target_: m4depthu.training.keras_adam.KerasAdam
_partial_: true
lr: 1.0e-4
betas: [0.9, 0.999]
eps: 1.0e-7
