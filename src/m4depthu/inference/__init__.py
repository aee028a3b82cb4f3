"""Running a trained M4Depth+U on your own sequences: streaming ``Predictor``, pose-file helpers,
output writers (predict.py) and the ONNX export (``python -m m4depthu.inference.onnx_export``)."""

from m4depthu.inference.predictor import DEFAULT_INPUT_SIZE, Prediction, Predictor
from m4depthu.poses.rigid import (
    CAMERA_AXES,
    POSE_FORMATS,
    PoseFileError,
    RelativeMotions,
    integrate_motions,
    load_kitti,
    load_matrices,
    load_poses,
    load_tum,
    relative_motion,
    relative_motions,
    save_kitti,
    save_tum,
    to_opencv_camera,
)

__all__ = [
    "CAMERA_AXES",
    "DEFAULT_INPUT_SIZE",
    "POSE_FORMATS",
    "PoseFileError",
    "Prediction",
    "Predictor",
    "RelativeMotions",
    "integrate_motions",
    "load_kitti",
    "load_matrices",
    "load_poses",
    "load_tum",
    "relative_motion",
    "relative_motions",
    "save_kitti",
    "save_tum",
    "to_opencv_camera",
]
