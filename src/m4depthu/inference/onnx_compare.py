"""onnxruntime against PyTorch on the same frames (``--check`` of the export CLI, the tests)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from m4depthu.inference.onnx_interface import MOTION_INPUT_NAMES, OUTPUT_NAMES, initial_state, state_names
from m4depthu.inference.onnx_streamer import OnnxStreamer
from m4depthu.model.network import M4DepthU
from m4depthu.uncertainty_mode import UncertaintyMode


def _test_frame(t: int, height: int, width: int) -> torch.Tensor:
    """A smooth, moving, colourful synthetic frame (1, 3, H, W) in [0.15, 0.85]."""
    y, x = torch.meshgrid(
        torch.arange(height, dtype=torch.float32), torch.arange(width, dtype=torch.float32), indexing="ij"
    )
    channels = [
        0.5 + 0.35 * torch.sin(0.11 * (x + 3 * t) * (1 + 0.2 * c) + 0.07 * y) * torch.cos(0.05 * y - 0.3 * c)
        for c in range(3)
    ]
    return torch.stack(channels).unsqueeze(0)


def relative_difference(value: np.ndarray, reference: np.ndarray, floor: float) -> float:
    """Max |value - reference| / max(|reference|, floor) over all entries."""
    return float(np.max(np.abs(value - reference) / np.maximum(np.abs(reference), floor)))


def compare_with_pytorch(
    net: M4DepthU, onnx_path: str | Path, frames: int = 5, depth_floor: float = 0.1
) -> dict[str, float]:
    """Run PyTorch ``net.step`` and onnxruntime side by side on ``frames`` synthetic frames (camera
    moving 0.5 m forward a frame with a slight rotation).

    Returns the max over frames of ``relative_difference`` on depth with ``depth_floor`` metres
    (``depth_*``; pixels nearer than the floor are compared in absolute terms, as depth = f / parallax
    amplifies relative errors without bound there) and with no floor (``depth_*_raw``), and on the
    evaluated uncertainty (``uncertainty_*``, floor 1e-3); ``*_per_step``: ORT is fed PyTorch's
    state every frame (the error of one step); ``*_free``: each side carries its own state (errors
    accumulate through the recurrence).
    """
    streamer = OnnxStreamer(onnx_path)
    height, width = streamer.height, streamer.width
    rotation = torch.tensor([[0.9998, 0.01, 0.015, 0.005]])
    rotation = rotation / rotation.norm()
    translation = torch.tensor([[0.05, -0.02, 0.5]])
    focal = torch.tensor([[width * 0.5, width * 0.5]])
    principal = torch.tensor([[width * 0.5, height * 0.5]])
    key = UncertaintyMode.parse(net.uncertainty_mode).evaluated_key
    state = None
    worst: dict[str, float] = {}

    def record(name: str, ort: dict[str, np.ndarray], torch_out: dict[str, torch.Tensor]) -> None:
        depth = torch_out["depth"].numpy()
        for metric, value in (
            (f"depth_{name}", relative_difference(ort["depth"], depth, depth_floor)),
            (f"depth_{name}_raw", relative_difference(ort["depth"], depth, 1e-30)),
            (f"uncertainty_{name}", relative_difference(ort[key], torch_out[key].numpy(), 1e-3)),
        ):
            worst[metric] = max(worst.get(metric, 0.0), value)

    for t in range(frames):
        image = _test_frame(t, height, width)
        inputs = [x.numpy() for x in (image, rotation, translation, focal, principal)]
        previous = None if state is None else [x.numpy() for level in state for x in level]
        with torch.no_grad():
            reference, state = net.step(image, rotation, translation, focal, principal, t == 0, state)
        record("free", streamer.step(*inputs), reference)
        feed = dict(zip(MOTION_INPUT_NAMES, inputs + [np.array([t == 0])]))
        feed.update(zip(state_names(streamer.levels), previous or initial_state(net, height, width)))
        record("per_step", dict(zip(OUTPUT_NAMES, streamer.session.run(list(OUTPUT_NAMES), feed))), reference)
    return worst
