"""Depth and depth-uncertainty metrics (torchmetrics ``Metric`` classes, DDP-safe states).

* :class:`EigenDepthMetrics` — AbsRel, SqRel, RMSE, RMSE_log, δ<1.25^k, averaged per image.
* :class:`SparsificationAuSE` — the paper's pixel-pooled AuSE (AbsRel, RMSE_log, δ<1.25).
* :class:`RobustMVDAuSE` — the Robust MVD benchmark's per-image normalised AuSE (AbsRel).

See docs/metrics.md.
"""

from m4depthu.metrics.depth import EIGEN_METRIC_NAMES, EigenDepthMetrics, eigen_per_image
from m4depthu.metrics.robustmvd import RobustMVDAuSE, rmvd_sparsification
from m4depthu.metrics.sparsification import (
    AUSE_METRIC_NAMES,
    SparsificationAuSE,
    binned_sparsification_curve,
    pixel_errors,
    pooled_ause,
)

__all__ = [
    "AUSE_METRIC_NAMES",
    "EIGEN_METRIC_NAMES",
    "EigenDepthMetrics",
    "RobustMVDAuSE",
    "SparsificationAuSE",
    "binned_sparsification_curve",
    "eigen_per_image",
    "pixel_errors",
    "pooled_ause",
    "rmvd_sparsification",
]
