"""Median milliseconds of one training step as train.py runs it (KerasAdam, U_rho loss), e.g.

    python bench/training_step_time.py [--size 64x64] [--batch 3] [--steps 12] [--compile]

Three warm-up steps, then ``--steps`` timed ones; the last line is ``<median> ms/step ...``.
``--compile``: the network's encoder and decoder wrapped in ``torch.compile`` (Inductor), the
warm-up steps' times printed (the first one compiles).
Used by bench/ab_training_step.sh to compare two trees on one machine, alternated.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

import bench_common as bc
from bench_training import make_batch
from m4depthu.losses import RelativeParallaxLoss
from m4depthu.model import M4DepthU
from m4depthu.training.keras_adam import KerasAdam


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=bc.parse_size, default=(64, 64))
    parser.add_argument("--batch", type=int, default=3)
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--compile", action="store_true", help="torch.compile the encoder and the decoder")
    args = parser.parse_args()
    info = bc.machine_info()
    print(f"machine: {bc.describe_cpu(info)}, torch {info['torch']}, threads {torch.get_num_threads()}, load {info['load_average_start']}")
    torch.manual_seed(0)
    net = M4DepthU().train()
    if args.compile:
        net.encode, net._decode = torch.compile(net.encode, dynamic=False), torch.compile(net._decode, dynamic=False)
    optimizer, loss = KerasAdam(net.parameters()), RelativeParallaxLoss()
    batch = make_batch(args.batch, 4, *args.size, "cpu")
    times = []
    for index in range(3 + args.steps):
        start = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        outputs = net(batch["image"], batch["rotation"], batch["translation"], batch["focal"], batch["principal"], batch["new_traj"])
        loss(outputs, batch)["loss"].backward()
        optimizer.step()
        if index >= 3:
            times.append(time.perf_counter() - start)
        elif args.compile:
            print(f"warm-up step {index}: {time.perf_counter() - start:.1f} s", flush=True)
    print(f"{statistics.median(times) * 1e3:.0f} ms/step (min {min(times) * 1e3:.0f}), load {bc.load_average()}")


if __name__ == "__main__":
    main()
