"""Training-window loading throughput (samples/s) with 0, 2 and 4 DataLoader workers.

Data: 384×384 Mid-Air-format files (the synthetic generator at --resolution, default 384, else
fake random-texture files), training windows of 4 frames with augmentation, batch 3.

    python bench/bench_dataloading.py [--root /tmp/m4depthu_bench] [--batches 20] [--fake]

Writes results/<--name>--<machine>.json (samples/s per worker count).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import bench_common as bc
from torch.utils.data import DataLoader

from m4depthu.data.datamodule import make_source
from m4depthu.data.midair_splits import generate_training_splits
from m4depthu.data.windows import TrainingWindowDataset, WindowSampler


def prepare(root: Path, resolution: int, fake: bool) -> Path:
    """Mid-Air-format data under ``root``; returns the split folder of the training CSVs."""
    if not (root / "splits" / "train_data").is_dir():
        if fake:
            sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/fake_datasets.py
            from tests.fake_datasets import write_fake_midair

            write_fake_midair(root, size=resolution, trajectories=4, rows=24)
        else:
            from m4depthu.data.synthetic import generate_synthetic_midair

            generate_synthetic_midair(
                root, seed=0, resolution=resolution, trajectories_per_climate=4, duration_s=4.0, climates=("sunny",)
            )
        generate_training_splits(root, root / "splits")
    return root / "splits" / "train_data"


def measure(dataset: TrainingWindowDataset, workers: int, batches: int, batch_size: int) -> float:
    sampler = WindowSampler(dataset, seed=0)
    loader = DataLoader(dataset, batch_size=batch_size, sampler=sampler, num_workers=workers, drop_last=True)
    count, start, epoch = 0, None, 0
    while count < batches + 2:
        sampler.set_epoch(epoch)
        for _ in loader:
            count += 1
            if count == 2:  # skip worker start-up and first decode
                start = time.perf_counter()
            if count >= batches + 2:
                break
        epoch += 1
    return batches * batch_size / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("/tmp/m4depthu_bench"))
    parser.add_argument("--resolution", type=int, default=384, help="side of the files on disk")
    parser.add_argument("--size", type=int, default=384, help="side of the network input")
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--batch-size", type=int, default=3)
    parser.add_argument("--workers", type=int, nargs="+", default=[0, 2, 4])
    parser.add_argument("--fake", action="store_true", help="random-texture files instead of the synthetic scene")
    parser.add_argument("--name", default="dataloading", help="suite name of the result file")
    args = parser.parse_args()
    machine = bc.machine_info()
    split = prepare(args.root, args.resolution, args.fake)
    dataset = TrainingWindowDataset(make_source("midair", args.root, split, (args.size, args.size)), seed=0)
    print(
        f"machine: {bc.describe_cpu(machine)}, {os.cpu_count()} CPUs visible; "
        f"files {args.resolution}², input {args.size}², {len(dataset)} windows"
    )
    rows = []
    for workers in args.workers:
        rate = measure(dataset, workers, args.batches, args.batch_size)
        rows.append(
            {"workers": workers, "windows_per_s": rate, "frames_per_s": 4 * rate, "load_average": bc.load_average()}
        )
        print(f"workers={workers}: {rate:.1f} windows/s ({4 * rate:.1f} frames/s)")
    report = {
        "machine": machine,
        "fake": args.fake,
        "file_resolution": args.resolution,
        "input_size": args.size,
        "batches": args.batches,
        "batch_size": args.batch_size,
        "windows": len(dataset),
        "rows": rows,
    }
    print(f"wrote {bc.write_result(args.name, report)}")


if __name__ == "__main__":
    main()
