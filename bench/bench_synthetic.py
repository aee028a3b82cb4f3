"""Time the generation of the default synthetic Mid-Air set (and one frame), e.g.

    python bench/bench_synthetic.py [--root /tmp/synthetic_bench] [--workers 2]
"""

from __future__ import annotations

import argparse
import os

import bench_common as bc
import shutil
import tempfile
import time
from pathlib import Path

from m4depthu.data.synthetic import CLIMATES, generate_synthetic_midair, render, trajectory_scene


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--root", type=Path, default=None, help="output folder (default: a temp dir, removed)")
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()

    scene, flight = trajectory_scene(0, CLIMATES["sunny"], 0, 1000)
    render(scene, flight.position[0], flight.attitude[0], 256)
    t0 = time.perf_counter()
    for g in range(0, 1000, 100):
        render(scene, flight.position[g], flight.attitude[g], 256)
    per_frame = (time.perf_counter() - t0) / 10

    root = args.root or Path(tempfile.mkdtemp(prefix="synthetic_bench_"))
    t0 = time.perf_counter()
    generate_synthetic_midair(root, workers=args.workers, overwrite=True)
    total = time.perf_counter() - t0
    files = [p for p in root.rglob("*") if p.is_file()]
    n_frames = sum(p.suffix == ".JPEG" for p in files)
    size_mb = sum(p.stat().st_size for p in files) / 1e6
    print(f"machine: {bc.describe_cpu(bc.machine_info())}, {os.cpu_count()} CPUs visible")
    print(f"one 256x256 frame (render only, 1 process): {per_frame:.3f} s")
    print(f"default set: {n_frames} frames (+ disparity PNGs), {size_mb:.1f} MB, {total:.1f} s wall")
    if args.root is None:
        shutil.rmtree(root)


if __name__ == "__main__":
    main()
