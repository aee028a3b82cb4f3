"""ATen operators of streaming frames (torch.profiler) in float32 or a deploy precision, e.g.

    python bench/studies/profile_deploy_ops.py --precision int8 [--size 384x384] [--frames 3]

Random weights (seed 0, as bench_inference.py); the network streams 12 frames first (the first
frame, int8's 8 calibration frames and warm-up), then ``--frames`` profiled ones. Prints the
machine and the operators by self CPU time (the profiler inflates small operators).
"""

import argparse
from pathlib import Path
import sys

import torch
from torch.profiler import ProfilerActivity, profile

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: bench_common and the maintained benches
import bench_common as bc
from bench_inference import Streamer, build
from m4depthu.inference.precision import set_refiner_precision


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--precision", default="int8", choices=["float32", "bf16", "int8"])
    parser.add_argument("--size", type=bc.parse_size, default=(384, 384))
    parser.add_argument("--frames", type=int, default=3)
    args = parser.parse_args()
    info = bc.machine_info()
    print(f"machine: {bc.describe_cpu(info)}, torch {info['torch']}, threads {torch.get_num_threads()}, load {info['load_average_start']}")
    stream = Streamer(set_refiner_precision(build("cpu"), args.precision), *args.size, "cpu")
    for _ in range(12):
        stream()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(args.frames):
            stream()
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=16))
    print(f"{args.precision}, {args.frames} frames; load {bc.load_average()}")


if __name__ == "__main__":
    main()
