"""The exported graph's interface: input, output and state tensor names, shapes and the initial
state (the graph itself: ``onnx_export``; a driver: ``onnx_streamer``)."""

from __future__ import annotations

import numpy as np

from m4depthu.model.network import M4DepthU

OPSET = 17
MOTION_INPUT_NAMES: tuple[str, ...] = ("image", "rotation", "translation", "focal", "principal", "new_traj")
OUTPUT_NAMES: tuple[str, ...] = (
    "depth",
    "para",
    "rel_uncertainty_depth",
    "rel_uncertainty_para",
    "uncertainty_depth",
    "uncertainty_para",
    "accuracy_depth",
)
STATE_FIELDS: tuple[str, ...] = ("features", "depth", "uncertainty")


def state_names(levels: int, prefix: str = "") -> list[str]:
    """``[prefix + "features_1", prefix + "depth_1", prefix + "uncertainty_1", ..., ..._L]``."""
    return [f"{prefix}{name}_{level}" for level in range(1, levels + 1) for name in STATE_FIELDS]


def state_shapes(net: M4DepthU, height: int, width: int) -> list[tuple[int, ...]]:
    """Shapes of the state tensors, in ``state_names`` order (batch 1)."""
    shapes = []
    for level, channels in enumerate(net.config.encoder_channels[: net.config.levels], start=1):
        h, w = height // 2**level, width // 2**level
        shapes += [(1, channels, h, w), (1, 1, h, w), (1, 1, h, w)]
    return shapes


def initial_state(net: M4DepthU, height: int, width: int) -> list[np.ndarray]:
    """State to feed with ``new_traj = True`` (ignored by the graph; finite so no NaN is computed):
    features 0, depth 1000 m, uncertainty 1."""
    return _initial_values(state_names(net.config.levels), state_shapes(net, height, width))


def _initial_values(names: list[str], shapes: list) -> list[np.ndarray]:
    values = {"features": 0.0, "depth": 1000.0, "uncertainty": 1.0}
    return [np.full(shape, values[name.rsplit("_", 1)[0]], np.float32) for name, shape in zip(names, shapes)]
