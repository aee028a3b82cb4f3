"""ATen operators of one training step (torch.profiler), to see what an overhead-bound step is made of.

    python bench/studies/profile_training_ops.py [--size 64x64] [--batch 3]

Two warm-up steps, then three profiled ones; prints the operators by self CPU time and the number
of operator calls per step (an exact count, whatever the machine's load; the times are not).
"""

import argparse
from pathlib import Path
import sys

import torch
from torch.profiler import ProfilerActivity, profile

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: bench_common and the maintained benches
import bench_common as bc
from bench_training import Trainer, make_batch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=bc.parse_size, default=(64, 64))
    parser.add_argument("--batch", type=int, default=3)
    args = parser.parse_args()
    info = bc.machine_info()
    print(f"machine: {bc.describe_cpu(info)}, torch {info['torch']}, threads {torch.get_num_threads()}, load {info['load_average_start']}")
    trainer = Trainer("cpu", amp=False)
    batch = make_batch(args.batch, 4, *args.size, "cpu")
    for _ in range(2):
        trainer.step(batch)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(3):
            trainer.step(batch)
    averages = prof.key_averages()
    print(averages.table(sort_by="self_cpu_time_total", row_limit=18))
    print(f"operator calls per step: {sum(e.count for e in averages) / 3:.0f}")


if __name__ == "__main__":
    main()
