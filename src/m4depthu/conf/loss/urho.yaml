# M4Depth+U_rho: the paper's relative-parallax uncertainty (Laplace likelihood on the parallax).
_target_: m4depthu.losses.RelativeParallaxLoss
uncertainty_mode: relative  # the mode RelativeParallaxLoss trains (it refuses another); the network is built in it
beta: 0.05  # reference code default; the paper writes beta = 0.02 (which produced Table I is unknown)
uncertainty_weight: 1.0
min_depth: 0.01
max_depth: 200.0
sparse_depth: false
straight_through_clip: false  # reference: no depth gradient outside [min_depth, max_depth] (the default run turns it on)
