"""predict.py's options: their defaults (one place) and their checks, before any file is read.

conf/predict.yaml sets every key; the defaults here apply to a configuration composed without one
(an older config, a hand-built ``DictConfig``) and must equal the YAML's (tests/test_option_defaults.py).
A bad value raises :class:`PredictError`, whose message starts with the key at fault.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, OmegaConf

from m4depthu.cpu_threads import DEFAULT_CPU_THREADS
from m4depthu.errors import UserError
from m4depthu.inference.precision import resolve_precision
from m4depthu.inference.predictor import DEFAULT_INTERVAL_COVERAGE, DEFAULT_PRECISION
from m4depthu.poses import files as pose_files
from m4depthu.poses.association import DEFAULT_MAX_POSE_DELAY

#: ``min_baseline=auto`` where frames are associated with poses by time (chosen with
#: bench/keyframe_baseline.py on validation flights: docs/predict.md, "Keyframes"); one pose per
#: frame in order estimates every frame (``min_baseline`` 0), as predict.py always did.
DEFAULT_MIN_BASELINE: float = 1.25

#: The value of each optional key where the configuration lacks it (conf/predict.yaml's values).
OPTION_DEFAULTS: dict[str, Any] = {
    "image_timestamps": "auto",
    "image_timestamps_unit": "auto",
    "pose_columns": {field: "timestamp" if field == "t" else field for field in pose_files.CSV_FIELDS},
    "pose_time_unit": "s",
    "camera_from_body": None,
    "body_from_camera": None,
    "time_offset": 0.0,
    "max_pose_delay": DEFAULT_MAX_POSE_DELAY,
    "min_baseline": "auto",
    "frame_stride": None,
    "intrinsics_scale_with_size": False,
    "device": "auto",
    "cpu_threads": DEFAULT_CPU_THREADS,
    "precision": DEFAULT_PRECISION,
    "output_dir": None,
    "overwrite": False,
    "min_translation": "auto",  # auto: the checkpoint's training spacing, else DEFAULT_MIN_TRANSLATION
    "interval_coverage": DEFAULT_INTERVAL_COVERAGE,
    "save_interval": True,
}


class PredictError(UserError, ValueError):
    """A problem with predict.py's inputs, reported without a traceback."""


def option(cfg: DictConfig, key: str) -> Any:
    """``cfg[key]``, or its default (:data:`OPTION_DEFAULTS`) where ``cfg`` lacks the key."""
    return cfg.get(key, OPTION_DEFAULTS[key])


def plain(value: Any) -> Any:
    """``value`` as plain Python containers (an OmegaConf node converted, anything else as is)."""
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


def number_option(cfg: DictConfig, key: str, minimum: float | None = 0.0, integer: bool = False):
    """``option(cfg, key)`` checked as a finite number (``integer``: an integer) >= ``minimum``;
    None, and ``"auto"`` where that is the default, pass unchanged."""
    value = option(cfg, key)
    if value is None or (value == "auto" and OPTION_DEFAULTS[key] == "auto"):
        return value
    try:
        number = int(value) if integer else float(value)
        if integer and number != float(value):
            raise ValueError
    except (TypeError, ValueError) as error:
        raise PredictError(f"{key}={value!r}: expected {'an integer' if integer else 'a number'}") from error
    if not math.isfinite(number) or (minimum is not None and number < minimum):
        raise PredictError(
            f"{key}={value!r}: expected a finite {'integer' if integer else 'number'}"
            + (f" >= {minimum:g}" if minimum is not None else "")
        )
    return number


def parse_intrinsics(value) -> list[float]:
    """``intrinsics=[fx, fy, cx, cy]`` (pixels of the input images) as 4 floats, fx and fy > 0."""
    try:
        k = [float(v) for v in value]
    except (TypeError, ValueError) as error:
        raise PredictError(f"intrinsics={value}: expected [fx, fy, cx, cy] in pixels of the input images") from error
    if len(k) != 4 or not all(math.isfinite(v) for v in k) or k[0] <= 0 or k[1] <= 0:
        raise PredictError(f"intrinsics={value}: expected 4 finite numbers [fx, fy, cx, cy] with fx, fy > 0")
    return k


def parse_range(value, key: str) -> tuple[float, float] | None:
    """A colour-map range ``[low, high]`` with 0 < low < high (None: per frame)."""
    if value is None:
        return None
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError) as error:
        raise PredictError(f"{key}={value}: expected [low, high] with 0 < low < high") from error
    if not (math.isfinite(high) and 0 < low < high):
        raise PredictError(f"{key}={list(value)}: expected [low, high] with 0 < low < high")
    return low, high


def parse_input_size(value) -> list[int] | None:
    """``input_size=[H, W]`` in pixels (None: the checkpoint's)."""
    if value is None:
        return None
    try:
        size = [int(v) for v in value]
    except (TypeError, ValueError) as error:
        raise PredictError(f"input_size={value}: expected [H, W] in pixels") from error
    if len(size) != 2 or min(size) <= 0:
        raise PredictError(f"input_size={value}: expected [H, W], two positive integers")
    return size


@dataclass(frozen=True)
class CheckedOptions:
    """The options predict.py parses, checked.

    ``min_baseline`` is metres, or None for auto (chosen once the association is known);
    ``frame_stride`` None or >= 1; ``depth_range`` (metres) and ``uncertainty_range`` None for per frame.
    """

    intrinsics: list[float]
    depth_range: tuple[float, float] | None
    uncertainty_range: tuple[float, float] | None
    min_baseline: float | None
    frame_stride: int | None


def check_options(cfg: DictConfig) -> CheckedOptions:
    """The options that need no file checked, in the order their errors are reported."""
    if cfg.pose_format not in pose_files.ALL_POSE_FORMATS:
        raise PredictError(
            f"pose_format={cfg.pose_format!r} is unknown; expected one of {list(pose_files.ALL_POSE_FORMATS)}"
        )
    intrinsics = parse_intrinsics(cfg.intrinsics)
    depth_range = parse_range(cfg.depth_range, "depth_range")
    uncertainty_range = parse_range(cfg.uncertainty_range, "uncertainty_range")
    baseline = number_option(cfg, "min_baseline")
    if isinstance(baseline, str) and baseline != "auto":
        raise PredictError(f"min_baseline={baseline!r}: expected auto or metres >= 0")
    stride = number_option(cfg, "frame_stride", 1, integer=True)
    return CheckedOptions(intrinsics, depth_range, uncertainty_range, None if baseline == "auto" else baseline, stride)


def check_precision(cfg: DictConfig) -> None:
    """``precision``: one of :mod:`m4depthu.inference.precision`'s names."""
    try:
        resolve_precision(str(option(cfg, "precision")))
    except ValueError as error:
        raise PredictError(str(error)) from error
