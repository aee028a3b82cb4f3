# torch.optim.Adam: epsilon after the bias correction, so eps=1e-7 here is NOT the reference's Adam
# (its effective epsilon is smaller by sqrt(1 - beta2^t): 31.6x at step 1). model/optimizer=adam
_target_: torch.optim.Adam
_partial_: true
lr: 1.0e-4
betas: [0.9, 0.999]
eps: 1.0e-7
