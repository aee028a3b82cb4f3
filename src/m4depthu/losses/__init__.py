"""The two uncertainty-training strategies of the paper (Hydra group ``loss``)."""

from m4depthu.losses.multilevel import MultiLevelLoss, level_weight
from m4depthu.losses.probabilistic import ProbabilisticDepthLoss
from m4depthu.losses.relative import RelativeParallaxLoss

__all__ = ["MultiLevelLoss", "ProbabilisticDepthLoss", "RelativeParallaxLoss", "level_weight"]
