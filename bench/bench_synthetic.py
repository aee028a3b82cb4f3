"""Time the generation of a synthetic Mid-Air set (and one frame), e.g.

    python bench/bench_synthetic.py [--root /tmp/synthetic_bench] [--workers 2]
    python bench/bench_synthetic.py --train-set --skip-frame   # the set train.py generates (conf/data/synthetic.yaml)

``--train-set``: the parameters of conf/data/synthetic.yaml (the default run's first minute)
instead of the API's defaults (256x256, 8 flights); --resolution, --trajectories-per-climate and
--duration-s change either. Writes results/<--name>--<machine>.json; the last line printed is the
set's summary (bench/ab_synthetic_generation.sh compares two trees with it).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import bench_common as bc

from m4depthu.data.synthetic import CLIMATES, generate_synthetic_midair, render, trajectory_scene

SYNTHETIC_CONFIG = Path(__file__).resolve().parents[1] / "src" / "m4depthu" / "conf" / "data" / "synthetic.yaml"


def train_set_options() -> dict:
    """The generator keywords train.py uses: the ``synthetic:`` block of conf/data/synthetic.yaml."""
    from omegaconf import OmegaConf

    return dict(OmegaConf.to_container(OmegaConf.load(SYNTHETIC_CONFIG).synthetic))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--root", type=Path, default=None, help="output folder (default: a temp dir, removed)")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument(
        "--train-set", action="store_true", help="the set of conf/data/synthetic.yaml (its synthetic: keys)"
    )
    parser.add_argument("--skip-frame", action="store_true", help="do not time a single 256x256 frame first")
    parser.add_argument("--resolution", type=int, default=None, help="image side (default: the set's)")
    parser.add_argument(
        "--trajectories-per-climate", type=int, default=None, help="flights per climate (default: the set's)"
    )
    parser.add_argument("--duration-s", type=float, default=None, help="seconds per flight (default: the set's)")
    parser.add_argument(
        "--name", default=None, help="suite name (default: synthetic_train_set or synthetic_default_set)"
    )
    args = parser.parse_args()
    machine = bc.machine_info()
    report: dict = {"machine": machine}
    print(f"machine: {bc.describe_cpu(machine)}, {os.cpu_count()} CPUs visible", flush=True)

    if not args.skip_frame:
        scene, flight = trajectory_scene(0, CLIMATES["sunny"], 0, 1000)
        render(scene, flight.position[0], flight.attitude[0], 256)
        t0 = time.perf_counter()
        for g in range(0, 1000, 100):
            render(scene, flight.position[g], flight.attitude[g], 256)
        report["frame_256_seconds"] = (time.perf_counter() - t0) / 10
        print(f"one 256x256 frame (render only, 1 process): {report['frame_256_seconds']:.3f} s")

    options = train_set_options() if args.train_set else {}
    for key in ("resolution", "trajectories_per_climate", "duration_s"):
        if getattr(args, key) is not None:
            options[key] = getattr(args, key)
    root = args.root or Path(tempfile.mkdtemp(prefix="synthetic_bench_"))
    t0 = time.perf_counter()
    generate_synthetic_midair(root, workers=args.workers, overwrite=True, **options)
    total = time.perf_counter() - t0
    files = [p for p in root.rglob("*") if p.is_file()]
    n_frames = sum(p.suffix == ".JPEG" for p in files)
    size_mb = sum(p.stat().st_size for p in files) / 1e6
    name = "train.py's set" if args.train_set else "default set"
    report.update(
        {
            "set": name,
            "options": options,
            "workers": args.workers,
            "frames": n_frames,
            "megabytes": size_mb,
            "seconds": total,
            "load_average": bc.load_average(),
        }
    )
    suite = args.name or ("synthetic_train_set" if args.train_set else "synthetic_default_set")
    print(f"wrote {bc.write_result(suite, report)}")
    print(
        f"{name}: {n_frames} frames (+ disparity PNGs), {size_mb:.1f} "
        f"MB, {total:.1f} s wall, load {report['load_average']}"
    )
    if args.root is None:
        shutil.rmtree(root)


if __name__ == "__main__":
    main()
