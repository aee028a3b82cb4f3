"""Training-step time against the number of decoder levels at the default run's size, interleaved.

    python bench/studies/bench_decoder_levels.py [--size 64x64] [--levels 6 5 4] [--rounds 6]

One network per level count (same seed), KerasAdam and RelativeParallaxLoss as train.py uses
them, batch 3 of 4-frame sequences; two warm-up steps each, then ``--rounds`` rounds that step
every network once in turn (a drift of the host's speed hits all alike). Prints the median
milliseconds per step. What fewer levels do to learning is a separate question
(bench/training_seeds.py, docs/performance.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import statistics
import time

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: bench_common and the maintained benches
import bench_common as bc
from bench_training import make_batch
from m4depthu.losses import RelativeParallaxLoss
from m4depthu.model import M4DepthU
from m4depthu.training.keras_adam import KerasAdam


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=bc.parse_size, default=(64, 64))
    parser.add_argument("--levels", type=int, nargs="+", default=[6, 5, 4])
    parser.add_argument("--rounds", type=int, default=6)
    args = parser.parse_args()
    info = bc.machine_info()
    print(f"machine: {bc.describe_cpu(info)}, torch {info['torch']}, threads {torch.get_num_threads()}, load {info['load_average_start']}")
    batch = make_batch(3, 4, *args.size, "cpu")
    setups = {}
    for levels in args.levels:
        torch.manual_seed(0)
        net = M4DepthU(levels=levels).train()
        setups[levels] = (net, KerasAdam(net.parameters()), RelativeParallaxLoss())

    def step(levels: int) -> None:
        net, optimizer, loss = setups[levels]
        optimizer.zero_grad(set_to_none=True)
        outputs = net(batch["image"], batch["rotation"], batch["translation"], batch["focal"], batch["principal"], batch["new_traj"])
        loss(outputs, batch)["loss"].backward()
        optimizer.step()

    for levels in setups:
        for _ in range(2):
            step(levels)
    times = {levels: [] for levels in setups}
    for _ in range(args.rounds):
        for levels in setups:
            start = time.perf_counter()
            step(levels)
            times[levels].append(time.perf_counter() - start)
    for levels, values in times.items():
        print(f"levels={levels}: {statistics.median(values) * 1e3:.0f} ms/step (min {min(values) * 1e3:.0f})")
    print(f"load at the end: {bc.load_average()}")


if __name__ == "__main__":
    main()
