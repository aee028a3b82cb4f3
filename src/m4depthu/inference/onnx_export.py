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

CLI (console script ``m4depthu-export-onnx``; ``key=value`` as the Hydra scripts, or ``--ckpt ...``)::

    python -m m4depthu.inference.onnx_export ckpt_path=model.ckpt out=model.onnx height=384 width=384 check=5
    python -m m4depthu.inference.onnx_export --ckpt model.ckpt --out model.onnx --height 384 --width 384 --check 5
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import warnings
from pathlib import Path

import torch
from torch import nn

from m4depthu.errors import USER_ERROR_STATUS, UserError
from m4depthu.inference.onnx_compare import compare_with_pytorch, relative_difference  # noqa: F401 - public names
from m4depthu.inference.onnx_interface import (  # noqa: F401 - public names of the export
    MOTION_INPUT_NAMES,
    OPSET,
    OUTPUT_NAMES,
    STATE_FIELDS,
    initial_state,
    state_names,
    state_shapes,
)
from m4depthu.inference.onnx_streamer import OnnxStreamer  # noqa: F401 - public name
from m4depthu.key_value_args import KeyValueArgumentParser
from m4depthu.model.checkpoint import load_network
from m4depthu.model.network import LevelState, M4DepthU
from m4depthu.optional_extras import require_extra
from m4depthu.result_files import atomic_write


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
        "Slice",
        g.op("Shape", input),
        g.op("Constant", value_t=torch.tensor([0])),
        g.op("Constant", value_t=torch.tensor([2])),
    )
    sizes = g.op(
        "Concat", batch_channels, g.op("Constant", value_t=torch.tensor(list(size), dtype=torch.int64)), axis_i=0
    )
    empty = g.op("Constant", value_t=torch.tensor([], dtype=torch.float32))
    return g.op(
        "Resize",
        input,
        empty,
        empty,
        sizes,
        coordinate_transformation_mode_s="half_pixel",
        mode_s="nearest",
        nearest_mode_s="round_prefer_ceil",
    )


def export_onnx(net: M4DepthU, path: str | Path, height: int, width: int, opset: int = OPSET) -> Path:
    """Write the streaming-step graph of ``net`` for (height, width) inputs to ``path`` (atomically).

    The model's metadata_props hold ``levels``, ``uncertainty_mode``, ``height``, ``width``, the
    network configuration (JSON) and the ``uncertainty_calibration`` the graph applies (JSON, "null"
    for none: a checkpoint written by ``eval.py calibrate=true`` exports calibrated uncertainties).
    """
    onnx = require_extra("onnx", "onnx", "the ONNX export")

    multiple = 2**net.config.levels
    if height <= 0 or width <= 0 or height % multiple or width % multiple:
        raise ValueError(f"height={height} width={width}: both must be positive multiples of 2^levels = {multiple}")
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
            # the post-hoc calibration applied to the uncertainty outputs inside the graph ("null": none)
            "uncertainty_calibration": json.dumps(
                net.uncertainty_calibration.to_dict() if net.uncertainty_calibration is not None else None
            ),
        }
        for key, value in meta.items():
            entry = model.metadata_props.add()
            entry.key, entry.value = key, value
        onnx.checker.check_model(model)
        onnx.save(model, str(tmp))

    return atomic_write(path, write)


def main(argv: list[str] | None = None) -> int:
    """``m4depthu-export-onnx``: returns 0, or 2 after one error line (a user error: bad argument,
    missing checkpoint, missing ``onnx`` extra)."""
    parser = KeyValueArgumentParser(
        prog="m4depthu-export-onnx",
        usage=f"%(prog)s ckpt_path=<ckpt> out=<file.onnx> [height=384] [width=384] [opset={OPSET}] [check=FRAMES]\n"
        "       %(prog)s --ckpt <ckpt> --out <file.onnx> [--height 384] [--width 384] "
        f"[--opset {OPSET}] [--check FRAMES]",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--ckpt", key="ckpt_path", required=True, type=Path, help="m4depthu checkpoint (training or save_network)"
    )
    parser.add_argument("--out", key="out", required=True, type=Path, help="output .onnx file")
    parser.add_argument(
        "--height", key="height", type=int, default=384, help="network input height (multiple of 2^levels)"
    )
    parser.add_argument(
        "--width", key="width", type=int, default=384, help="network input width (multiple of 2^levels)"
    )
    parser.add_argument("--opset", key="opset", type=int, default=OPSET)
    parser.add_argument(
        "--check",
        key="check",
        type=int,
        default=0,
        metavar="FRAMES",
        help="compare with PyTorch on this many random frames",
    )
    args = parser.parse_args(argv)
    try:
        require_extra("onnx", "onnx", "the ONNX export")  # before loading the checkpoint
        if args.check:
            require_extra("onnxruntime", "onnx", f"check={args.check}")
        net = load_network(args.ckpt)
        path = export_onnx(net, args.out, args.height, args.width, args.opset)
    except (UserError, OSError, ValueError) as error:
        print(f"{parser.prog}: error: {' '.join(str(error).split())}", file=sys.stderr)
        return USER_ERROR_STATUS
    print(f"wrote {path} ({args.height}x{args.width}, {net.config.levels} levels, {net.uncertainty_mode} uncertainty)")
    if args.check:
        diff = compare_with_pytorch(net, path, args.check)
        print(f"onnxruntime vs PyTorch over {args.check} frames (max relative differences):")
        for name, value in diff.items():
            print(f"  {name}: {value:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
