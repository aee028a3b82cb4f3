"""Pixel by pixel, how far precision=int8's depth is from float32's on the synthetic validation flights, e.g.

    python bench/int8_depth_agreement.py --checkpoint best.ckpt --name int8_depth_agreement
    python bench/int8_depth_agreement.py --checkpoint best.ckpt --schemes full_range seven_bit_activations

A trained checkpoint streams the validation flights of data=synthetic (whole trajectories, frame
by frame, at its training size) through the exact float32 network and through int8 networks with
the given integer schemes (``m4depthu.inference.int8``). ``native`` is the scheme this CPU takes;
the others are forced, so that on a CPU without VNNI ``full_range`` shows what its saturating int16
pair sums do. Reports, over the valid pixels of every frame after the int8 calibration frames, the
median / p90 / max of |depth_int8 - depth_float32| / depth_float32. The CPU model, its flags and the
scheme the kernel probe chose are printed and stored in results/<--name>--<machine>.json.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import bench_common as bc
import torch
from hydra import compose, initialize_config_dir

import m4depthu.inference.int8 as int8_module
from m4depthu.inference.int8 import DEFAULT_CALIBRATION_CALLS
from m4depthu.inference.precision import set_refiner_precision
from m4depthu.model.checkpoint import load_network
from m4depthu.model.stream import DepthStream, frame_at

REPO = Path(__file__).resolve().parents[1]
SCHEMES = {
    "full_range": int8_module.FULL_RANGE,
    "seven_bit_activations": int8_module.SEVEN_BIT_ACTIVATIONS,
    "seven_bit_weights": int8_module.SEVEN_BIT_WEIGHTS,
}


def int8_network(net: torch.nn.Module, scheme_name: str) -> torch.nn.Module:
    """A copy of ``net`` with int8 refiners in ``scheme_name`` ("native": this CPU's own)."""
    scheme = None if scheme_name == "native" else SCHEMES[scheme_name]
    return set_refiner_precision(copy.deepcopy(net), "int8", int8_scheme=scheme)


def validation_loader(image_size: list[int], extra_overrides: list[str] = ()):
    """The validation flights of data=synthetic at ``image_size`` (generated on first use into
    data_cache/, or where ``extra_overrides`` such as ``paths.cache_dir=...`` put them)."""
    overrides = [
        f"paths.cache_dir={REPO / 'data_cache'}",
        "data=synthetic",
        f"data.image_size=[{image_size[0]},{image_size[1]}]",
        *extra_overrides,
    ]
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    from hydra.utils import instantiate

    datamodule = instantiate(cfg.data)
    datamodule.prepare_data()
    return datamodule.val_dataloader()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument(
        "--schemes",
        nargs="+",
        default=["native", "full_range", "seven_bit_activations", "seven_bit_weights"],
        choices=["native", *SCHEMES],
    )
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--name", default="int8_depth_agreement")
    parser.add_argument(
        "--max-frames", type=int, default=None, help="stop after this many streamed frames (default: all)"
    )
    parser.add_argument(
        "overrides", nargs="*", help="train.py config overrides of the data (after --), e.g. paths.cache_dir=..."
    )
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    machine = bc.machine_info("cpu")
    native = int8_module.native_int8_scheme()
    print(f"machine: {bc.describe_cpu(machine)}, int8 scheme chosen here: {native.name if native else None}")
    exact = load_network(args.checkpoint)
    checkpoint = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
    size = checkpoint["m4depthu"].get("input_size") or [64, 64]
    streams = {"float32": DepthStream(exact)} | {name: DepthStream(int8_network(exact, name)) for name in args.schemes}
    errors: dict[str, list[torch.Tensor]] = {name: [] for name in args.schemes}
    frames_seen = 0
    with torch.inference_mode():
        for batch in validation_loader(size, args.overrides):
            if args.max_frames is not None and frames_seen >= args.max_frames:
                break
            for t in range(batch["image"].shape[1]):
                frame = frame_at(batch, t)
                outputs = {name: stream.step(frame)[0]["depth"] for name, stream in streams.items()}
                frames_seen += 1
                if frames_seen <= DEFAULT_CALIBRATION_CALLS + 1:  # float32 frames while int8 calibrates
                    continue
                reference = outputs["float32"]
                valid = torch.isfinite(reference) & (reference > 0)
                for name in args.schemes:
                    errors[name].append(((outputs[name] - reference).abs() / reference)[valid].flatten())
    report = {
        "machine": machine,
        "checkpoint": str(args.checkpoint),
        "native_scheme": native.name if native else None,
        "frames": frames_seen,
        "relative_depth_difference": {},
    }
    for name, chunks in errors.items():
        values = torch.cat(chunks).double()
        row = {
            "median": float(values.median()),
            "p90": float(values.quantile(0.9)),
            "max": float(values.max()),
            "pixels": int(values.numel()),
        }
        report["relative_depth_difference"][name] = row
        print(
            f"{name:>22}: |int8 - float32| / float32 median {100 * row['median']:.2f} %, p90 {100 * row['p90']:.2f} %, "
            f"max {100 * row['max']:.1f} % ({row['pixels']} pixels, {frames_seen} frames)"
        )
    print(f"wrote {bc.write_result(args.name, report)}")


if __name__ == "__main__":
    main()
