"""Export one streaming step of M4Depth+U to ONNX, with the temporal state as explicit tensors.

Graph (batch 1, fixed H x W, opset 17, legacy TorchScript exporter ``dynamo=False``):

* inputs: ``image`` (1, 3, H, W) RGB in [0, 1]; ``rotation`` (1, 4) quaternion (w, x, y, z) current ->
  previous camera; ``translation`` (1, 3) metres; ``focal``, ``principal`` (1, 2) pixels at (H, W);
  ``new_traj`` (1,) bool; and per level l = 1..L (finest first) the state ``features_l``
  (1, C_l, H/2^l, W/2^l), ``depth_l`` and ``uncertainty_l`` (1, 1, H/2^l, W/2^l);
* outputs: the full-resolution maps of ``M4DepthU.step`` (``OUTPUT_NAMES``, (1, 1, H, W) each) and
  the next state ``next_features_l``, ``next_depth_l``, ``next_uncertainty_l``.

First frame of a trajectory: the graph computes both the first-frame path and the continuation
path and selects with ``Where(new_traj, ...)`` (``torch.where``), so one graph serves every frame.
On a first frame the state inputs are ignored; feed ``initial_state`` (finite values) there, and
afterwards the previous call's ``next_*`` outputs. The first-frame path has no refiner, so the
extra cost is a few elementwise ops per level.

CLI::

    python -m m4depthu.inference.onnx_export --ckpt model.ckpt --out model.onnx --height 384 --width 384 --check 5
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from m4depthu.model.stream import FRAME_KEYS, says_new_trajectory
from m4depthu.uncertainty_mode import UncertaintyMode
from m4depthu.result_files import atomic_write
from m4depthu.model.checkpoint import load_network
from m4depthu.model.network import LevelState, M4DepthU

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


class StreamingStep(nn.Module):
    """``M4DepthU.step`` as a graph: both first-frame and continuation paths, selected by ``new_traj``."""

    def __init__(self, net: M4DepthU) -> None:
        super().__init__()
        self.net = net

    def forward(self, image, rotation, translation, focal, principal, new_traj, *flat_state):
        levels = self.net.config.levels
        state = tuple(LevelState(*flat_state[3 * i : 3 * i + 3]) for i in range(levels))
        first, first_state = self.net.step(image, rotation, translation, focal, principal, True, None)
        later, later_state = self.net.step(image, rotation, translation, focal, principal, False, state)
        select = new_traj.view(-1, 1, 1, 1)
        outputs = [torch.where(select, first[k], later[k]) for k in OUTPUT_NAMES]
        next_state = []
        for a, b in zip(first_state, later_state):
            next_state += [torch.where(select, x, y) for x, y in zip(a, b)]
        return (*outputs, *next_state)


def _nearest_exact_symbolic(g, input, output_size, scales):  # noqa: A002 - exporter's argument names
    """aten::_upsample_nearest_exact2d (TF2 nearest: out j <- in floor((j + 0.5) · in / out)) as ONNX
    Resize: half_pixel gives x = (j + 0.5) · in / out - 0.5, and round_prefer_ceil(x) = floor(x + 0.5)."""
    from torch.onnx import symbolic_helper

    size = symbolic_helper._maybe_get_const(output_size, "is")
    batch_channels = g.op(
        "Slice", g.op("Shape", input), g.op("Constant", value_t=torch.tensor([0])), g.op("Constant", value_t=torch.tensor([2]))
    )
    sizes = g.op("Concat", batch_channels, g.op("Constant", value_t=torch.tensor(list(size), dtype=torch.int64)), axis_i=0)
    empty = g.op("Constant", value_t=torch.tensor([], dtype=torch.float32))
    return g.op(
        "Resize", input, empty, empty, sizes, coordinate_transformation_mode_s="half_pixel", mode_s="nearest", nearest_mode_s="round_prefer_ceil"
    )


def export_onnx(net: M4DepthU, path: str | Path, height: int, width: int, opset: int = OPSET) -> Path:
    """Write the streaming-step graph of ``net`` for (height, width) inputs to ``path`` (atomically).

    The model's metadata_props hold ``levels``, ``uncertainty_mode``, ``height``, ``width`` and the
    network configuration (JSON).
    """
    import onnx

    multiple = 2**net.config.levels
    if height <= 0 or width <= 0 or height % multiple or width % multiple:
        raise ValueError(f"--height {height} --width {width}: both must be positive multiples of 2^levels = {multiple}")
    net = copy.deepcopy(net).cpu().eval()  # the caller's network stays where it is
    torch.onnx.register_custom_op_symbolic("aten::_upsample_nearest_exact2d", _nearest_exact_symbolic, opset)
    levels = net.config.levels
    example = (
        torch.rand(1, 3, height, width),
        torch.tensor([[1.0, 0.0, 0.0, 0.0]]),
        torch.tensor([[0.0, 0.0, 0.1]]),
        torch.tensor([[width / 2.0, width / 2.0]]),
        torch.tensor([[width / 2.0, height / 2.0]]),
        torch.tensor([False]),
        *(torch.from_numpy(s) for s in initial_state(net, height, width)),
    )
    input_names = list(MOTION_INPUT_NAMES) + state_names(levels)
    output_names = list(OUTPUT_NAMES) + state_names(levels, "next_")

    def write(tmp: Path) -> None:
        with torch.no_grad(), warnings.catch_warnings():
            # Shapes are fixed at export (H, W, batch 1): Python ints taken from them are meant to be constants.
            warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
            warnings.filterwarnings("ignore", message="Constant folding - Only steps=1")
            torch.onnx.export(
                StreamingStep(net),
                example,
                str(tmp),
                input_names=input_names,
                output_names=output_names,
                opset_version=opset,
                dynamo=False,
            )
        model = onnx.load(str(tmp))
        meta = {
            "levels": str(levels),
            "uncertainty_mode": net.uncertainty_mode,
            "height": str(height),
            "width": str(width),
            "network_config": json.dumps(net.config.to_dict()),
            "first_frame": "new_traj=True: state inputs ignored, outputs are the 1000 m prior (not an estimate)",
        }
        for key, value in meta.items():
            entry = model.metadata_props.add()
            entry.key, entry.value = key, value
        onnx.checker.check_model(model)
        onnx.save(model, str(tmp))

    return atomic_write(path, write)


class OnnxStreamer:
    """Minimal onnxruntime driver of an exported step that keeps the state (CPU by default).

    ``step_frame(frame)`` follows ``m4depthu.model.stream``'s contract (the frame's ``new_traj`` or
    a missing state starts a trajectory), as ``DepthStream.step`` does for the PyTorch network.
    """

    def __init__(self, path: str | Path, providers: list[str] | None = None) -> None:
        import onnxruntime

        self.session = onnxruntime.InferenceSession(str(path), providers=providers or ["CPUExecutionProvider"])
        meta = self.session.get_modelmeta().custom_metadata_map
        self.levels = int(meta["levels"])
        self.height, self.width = int(meta["height"]), int(meta["width"])
        self._shapes = {i.name: i.shape for i in self.session.get_inputs()}
        self.reset()

    def reset(self) -> None:
        self._state: list[np.ndarray] | None = None

    def step(self, image, rotation, translation, focal, principal) -> dict[str, np.ndarray]:
        """One frame (numpy float32, batch 1, as the graph inputs); starts a trajectory after
        ``reset()``. Returns the ``OUTPUT_NAMES`` maps (1, 1, H, W)."""
        first = self._state is None
        names = state_names(self.levels)
        state = self._state or _initial_values(names, [self._shapes[n] for n in names])
        feed = dict(zip(MOTION_INPUT_NAMES, (image, rotation, translation, focal, principal, np.array([first]))))
        feed.update(zip(names, state))
        feed = {k: np.asarray(v, dtype=bool if k == "new_traj" else np.float32) for k, v in feed.items()}
        results = self.session.run(None, feed)
        self._state = results[len(OUTPUT_NAMES) :]
        return dict(zip(OUTPUT_NAMES, results[: len(OUTPUT_NAMES)]))

    def step_frame(self, frame: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], bool]:
        """One frame as a mapping (tensors or arrays, batch 1): ``(outputs, new_traj)``."""
        if says_new_trajectory(frame):
            self.reset()
        new_traj = self._state is None
        as_numpy = lambda x: x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)  # noqa: E731
        return self.step(*(as_numpy(frame[k]) for k in FRAME_KEYS)), new_traj


def _test_frame(t: int, height: int, width: int) -> torch.Tensor:
    """A smooth, moving, colourful synthetic frame (1, 3, H, W) in [0.15, 0.85]."""
    y, x = torch.meshgrid(torch.arange(height, dtype=torch.float32), torch.arange(width, dtype=torch.float32), indexing="ij")
    channels = [0.5 + 0.35 * torch.sin(0.11 * (x + 3 * t) * (1 + 0.2 * c) + 0.07 * y) * torch.cos(0.05 * y - 0.3 * c) for c in range(3)]
    return torch.stack(channels).unsqueeze(0)


def relative_difference(value: np.ndarray, reference: np.ndarray, floor: float) -> float:
    """max |value - reference| / max(|reference|, floor) over all entries."""
    return float(np.max(np.abs(value - reference) / np.maximum(np.abs(reference), floor)))


def compare_with_pytorch(net: M4DepthU, onnx_path: str | Path, frames: int = 5, depth_floor: float = 0.1) -> dict[str, float]:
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ckpt", required=True, type=Path, help="m4depthu checkpoint (training or save_network)")
    parser.add_argument("--out", required=True, type=Path, help="output .onnx file")
    parser.add_argument("--height", type=int, default=384, help="network input height (multiple of 2^levels)")
    parser.add_argument("--width", type=int, default=384, help="network input width (multiple of 2^levels)")
    parser.add_argument("--opset", type=int, default=OPSET)
    parser.add_argument("--check", type=int, default=0, metavar="FRAMES", help="compare with PyTorch on this many random frames")
    args = parser.parse_args(argv)
    try:
        net = load_network(args.ckpt)
        path = export_onnx(net, args.out, args.height, args.width, args.opset)
    except (OSError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"wrote {path} ({args.height}x{args.width}, {net.config.levels} levels, {net.uncertainty_mode} uncertainty)")
    if args.check:
        diff = compare_with_pytorch(net, path, args.check)
        print(f"onnxruntime vs PyTorch over {args.check} frames (max relative differences):")
        for name, value in diff.items():
            print(f"  {name}: {value:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
