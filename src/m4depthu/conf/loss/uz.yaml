# M4Depth+U_z: the probabilistic baseline (Laplace likelihood on the linear depth).
_target_: m4depthu.losses.ProbabilisticDepthLoss
uncertainty_mode: probabilistic  # the mode ProbabilisticDepthLoss trains (it refuses another); the network is built in it
beta: 0.05  # reference code default; the paper writes beta = 0.02
uncertainty_weight: 1.0
min_depth: 0.01
max_depth: 200.0   # also the far cut-off of the uncertainty term (the paper says 400 m; the code masks gt >= 200 m)
linear_clip: 400.0
sparse_depth: false
straight_through_clip: false  # reference: no depth gradient outside [min_depth, max_depth] (the default run turns it on)
