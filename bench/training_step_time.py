"""Median milliseconds of one training step as train.py runs it (KerasAdam, U_rho loss), e.g.

    python bench/training_step_time.py [--size 64x64] [--batch 3] [--steps 12] [--compile]

Three warm-up steps, then ``--steps`` timed ones; writes results/<--name>--<machine>.json, and the
last line printed is ``<median> ms/step ...``. ``--compile``: the network wrapped in
``torch.compile`` (Inductor), the warm-up steps' times printed (the first one compiles).
Used by bench/ab_training_step.sh to compare two trees on one machine, alternated.
"""

from __future__ import annotations

import argparse
import statistics
import time

import bench_common as bc
import torch
from bench_training import make_batch

from m4depthu.losses import RelativeParallaxLoss
from m4depthu.model import M4DepthU
from m4depthu.training.keras_adam import KerasAdam


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=bc.parse_size, default=(64, 64))
    parser.add_argument("--batch", type=int, default=3)
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--compile", action="store_true", help="torch.compile the network")
    parser.add_argument("--name", default="training_step_time", help="suite name of the result file")
    args = parser.parse_args()
    info = bc.machine_info()
    print(
        f"machine: {bc.describe_cpu(info)}, torch {info['torch']}, threads "
        f"{torch.get_num_threads()}, load {info['load_average_start']}"
    )
    torch.manual_seed(0)
    net = M4DepthU().train()
    optimizer, loss = KerasAdam(net.parameters()), RelativeParallaxLoss()
    if args.compile:
        net = torch.compile(net, dynamic=False)
    batch = make_batch(args.batch, 4, *args.size, "cpu")
    times, warmup = [], []
    for index in range(3 + args.steps):
        start = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        outputs = net(
            batch["image"],
            batch["rotation"],
            batch["translation"],
            batch["focal"],
            batch["principal"],
            batch["new_traj"],
        )
        loss(outputs, batch)["loss"].backward()
        optimizer.step()
        if index >= 3:
            times.append(time.perf_counter() - start)
        else:
            warmup.append(time.perf_counter() - start)
            if args.compile:
                print(f"warm-up step {index}: {warmup[-1]:.1f} s", flush=True)
    report = {
        "machine": info,
        "size": list(args.size),
        "batch": args.batch,
        "frames": 4,
        "compile": args.compile,
        "warmup_seconds": warmup,
        "step_seconds": bc.quantiles(times),
        "load_average": bc.load_average(),
    }
    print(f"wrote {bc.write_result(args.name, report)}")
    print(f"{statistics.median(times) * 1e3:.0f} ms/step (min {min(times) * 1e3:.0f}), load {report['load_average']}")


if __name__ == "__main__":
    main()
