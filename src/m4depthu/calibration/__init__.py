"""Is the uncertainty calibrated, and how to make it so: the error model each loss implies,
its calibration metrics' building blocks, and the post-hoc monotone map (docs/metrics.md)."""

from m4depthu.calibration.error_model import DepthErrorModel, laplace_half_width
from m4depthu.calibration.uncertainty_map import CalibrationError, UncertaintyCalibration

__all__ = ["CalibrationError", "DepthErrorModel", "UncertaintyCalibration", "laplace_half_width"]
