"""m4depthu: M4Depth+U in PyTorch Lightning + Hydra.

The names users import (README.md, docs/) are available from the package itself::

    from m4depthu import M4DepthU, Predictor, load_poses, RelativeParallaxLoss, SparsificationAuSE

Each is the object of its subpackage (``m4depthu.M4DepthU is m4depthu.model.M4DepthU``), imported
on first use (PEP 562), so ``import m4depthu`` imports neither torch nor Lightning.

Importing any part of the package registers the OmegaConf resolvers that conf/ uses (train.yaml's
defaults list needs them), so composing the configuration from Python works after any m4depthu import.
"""

from __future__ import annotations

import importlib
from typing import Any

import m4depthu.config_resolvers  # noqa: F401

#: Where each public name lives: name -> module that defines or exports it.
_WHERE: dict[str, str] = {
    # the network, its weights and its streaming
    "M4DepthU": "m4depthu.model",
    "M4DepthUConfig": "m4depthu.model",
    "load_reference_weights": "m4depthu.model.reference_weights",
    "save_network": "m4depthu.model.checkpoint",
    "load_network": "m4depthu.model.checkpoint",
    "DepthStream": "m4depthu.model.stream",
    # running it on your own sequences (docs/predict.md)
    "Predictor": "m4depthu.inference",
    "Prediction": "m4depthu.inference",
    "load_poses": "m4depthu.poses.rigid",
    "load_tum": "m4depthu.poses.rigid",
    "load_kitti": "m4depthu.poses.rigid",
    "relative_motion": "m4depthu.poses.rigid",
    "relative_motions": "m4depthu.poses.rigid",
    "integrate_motions": "m4depthu.poses.rigid",
    # the two uncertainty-training strategies (Hydra group loss)
    "ProbabilisticDepthLoss": "m4depthu.losses",
    "RelativeParallaxLoss": "m4depthu.losses",
    "MultiLevelLoss": "m4depthu.losses",
    # metrics and the evaluation protocol (docs/metrics.md, docs/evaluation.md)
    "EigenDepthMetrics": "m4depthu.metrics",
    "SparsificationAuSE": "m4depthu.metrics",
    "RobustMVDAuSE": "m4depthu.metrics",
    "CalibrationMetrics": "m4depthu.metrics.calibration",
    "EvaluationProtocol": "m4depthu.evaluation",
    "UncertaintyCalibration": "m4depthu.calibration",
    # the embedded synthetic data set (docs/synthetic.md)
    "generate_synthetic_midair": "m4depthu.data.synthetic",
}

__all__ = [
    "CalibrationMetrics",
    "DepthStream",
    "EigenDepthMetrics",
    "EvaluationProtocol",
    "M4DepthU",
    "M4DepthUConfig",
    "MultiLevelLoss",
    "Prediction",
    "Predictor",
    "ProbabilisticDepthLoss",
    "RelativeParallaxLoss",
    "RobustMVDAuSE",
    "SparsificationAuSE",
    "UncertaintyCalibration",
    "generate_synthetic_midair",
    "integrate_motions",
    "load_kitti",
    "load_network",
    "load_poses",
    "load_reference_weights",
    "load_tum",
    "relative_motion",
    "relative_motions",
    "save_network",
]


def __getattr__(name: str) -> Any:
    """The public ``name`` from its subpackage, imported on first access and then cached."""
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
