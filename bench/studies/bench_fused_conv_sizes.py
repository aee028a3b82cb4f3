"""Fused conv + LeakyReLU (one oneDNN call) against conv then LeakyReLU, per map size, at inference.

    python bench/studies/bench_fused_conv_sizes.py [--sizes 64x64 384x384] [--rounds 4]

For every ``conv_leaky_relu`` call of one streamed frame (batch 1, float32, the memory format the
network gives it), the median microseconds of both formulations over alternated rounds and
whether their outputs are bitwise equal; then per map area the summed time of one frame's calls.
A threshold (fuse only maps of at least 32x32) chosen from it was measured and reverted: unfused
small convs change the bits with the thread count (docs/performance.md). Nothing is asserted.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import collections
import statistics
import time

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: bench_common and the maintained benches
import bench_common as bc
from bench_training import make_batch
from m4depthu.model import M4DepthU, fused_conv
from m4depthu.model.fast_paths import fast_paths
from m4depthu.model.stream import DepthStream, frame_at


def conv_calls(size: tuple[int, int]) -> list[tuple[torch.nn.Conv2d, torch.Tensor]]:
    """Every (conv, input) that ``conv_leaky_relu`` sees in one continuation frame."""
    torch.manual_seed(0)
    net = M4DepthU().eval()
    batch = make_batch(1, 3, *size, "cpu")
    stream = DepthStream(net)
    calls: list[tuple[torch.nn.Conv2d, torch.Tensor]] = []
    original = fused_conv.float_conv_leaky_relu

    def record(conv, x, negative_slope=0.1):
        calls.append((conv, x.clone(memory_format=torch.preserve_format)))
        return original(conv, x, negative_slope)

    with torch.inference_mode():
        stream.step(frame_at(batch, 0))
        stream.step(frame_at(batch, 1))
        fused_conv.float_conv_leaky_relu = record
        try:
            stream.step(frame_at(batch, 2))
        finally:
            fused_conv.float_conv_leaky_relu = original
    return calls


def fused(conv, x):
    return torch.ops.mkldnn._convolution_pointwise(x, conv.weight, conv.bias, list(conv.padding), list(conv.stride),
                                                   list(conv.dilation), conv.groups, "leaky_relu", [0.1], "")


def unfused(conv, x):
    return F.leaky_relu(conv(x), 0.1)


def time_us(fn, conv, x, repeats: int) -> float:
    fn(conv, x)
    start = time.perf_counter()
    for _ in range(repeats):
        fn(conv, x)
    return (time.perf_counter() - start) / repeats * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=bc.parse_size, nargs="+", default=[(64, 64), (384, 384)])
    parser.add_argument("--rounds", type=int, default=4)
    args = parser.parse_args()
    info = bc.machine_info()
    print(f"machine: {bc.describe_cpu(info)}, torch {info['torch']}, threads {torch.get_num_threads()}, load {info['load_average_start']}")
    for size in args.sizes:
        calls = conv_calls(size)
        per_area: dict[int, list[float]] = collections.defaultdict(lambda: [0.0, 0.0, 0])
        print(f"\n{size[0]}x{size[1]}: {len(calls)} conv + LeakyReLU calls per frame")
        print("input (B, C, H, W)      C_out  stride  fused us  unfused us  equal")
        with torch.inference_mode(), fast_paths(fuse_on_cpu=True):
            for conv, x in calls:
                repeats = max(3, int(2e4 // max(1, x.shape[-1] * x.shape[-2])))
                times = {"fused": [], "unfused": []}
                for _ in range(args.rounds):
                    times["fused"].append(time_us(fused, conv, x, repeats))
                    times["unfused"].append(time_us(unfused, conv, x, repeats))
                a, b = statistics.median(times["fused"]), statistics.median(times["unfused"])
                equal = torch.equal(fused(conv, x), unfused(conv, x))
                area = x.shape[-1] * x.shape[-2]
                per_area[area][0] += a
                per_area[area][1] += b
                per_area[area][2] += 1
                print(f"{str(tuple(x.shape)):22s} {conv.out_channels:5d}  {conv.stride[0]:6d}  {a:8.0f}  {b:10.0f}  {equal}")
        print("input map area (px): calls, fused ms, unfused ms per frame")
        for area, (a, b, n) in sorted(per_area.items()):
            print(f"  {area:7d}: {n:3d} calls, fused {a / 1e3:7.2f} ms, unfused {b / 1e3:7.2f} ms  {'<- unfused faster' if b < a else ''}")
    print(f"load at the end {bc.load_average()}")


if __name__ == "__main__":
    main()
