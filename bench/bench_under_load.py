"""Speed beside other busy processes: a streaming frame and a training step, quiet and loaded.

    python bench/bench_under_load.py                       # 128x128 frames, 64x64 training steps
    python bench/bench_under_load.py --rounds 3 --configs torch_default threads1 auto

For every round, every configuration and every number of competitors (0, 1, 2 by default) a fresh
worker process runs with that configuration's environment (OpenMP settings must be set before
torch starts) while the parent keeps that many busy-looping competitor processes alive on the same
CPUs (each bounded in time, killed after the measurement). Rounds interleave the configurations
so that a drift of the host shows as spread, not as a difference. Per cell: the median frame time
(ms) and training-step time (s) and their ratio to the same configuration's quiet time.

Configurations:

* ``torch_default``: what torch does by itself (one intra-op thread per CPU, libgomp's defaults);
* ``threads1``: ``torch.set_num_threads(1)``;
* ``passive``: all threads, ``OMP_WAIT_POLICY=PASSIVE`` (threads sleep instead of spinning at barriers);
* ``auto``: the project's default (``cpu_threads=auto``, ``m4depthu.cpu_threads.ThreadGovernor``):
  every unit timed, the other thread counts probed after the warm-up, on a slowdown and every
  150 units; it needs a few units to settle, so give it ``--frames`` / ``--steps`` of 15 or more.

Writes results/<--name>--<machine>.json with the machine (CPU model and flags) and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import bench_common as bc

REPO = Path(__file__).resolve().parents[1]
CONFIGS: dict[str, dict[str, str]] = {
    "torch_default": {},
    "threads1": {"M4DEPTHU_BENCH_THREADS": "1"},
    "passive": {"OMP_WAIT_POLICY": "PASSIVE"},
    "auto": {"M4DEPTHU_BENCH_AUTO": "1"},
}
COMPETITOR = "import time\nend = time.time() + {seconds}\nwhile time.time() < end:\n    pass\n"


# --------------------------------------------------------------------------- worker (child process)
def worker(task: str, size: tuple[int, int], count: int) -> dict:
    import torch

    from m4depthu.cpu_threads import ThreadGovernor

    if os.environ.get("M4DEPTHU_BENCH_THREADS"):
        torch.set_num_threads(int(os.environ["M4DEPTHU_BENCH_THREADS"]))
    governor = ThreadGovernor() if os.environ.get("M4DEPTHU_BENCH_AUTO") else None
    if governor is not None:
        governor.start()
    height, width = size
    times: list[float] = []
    if task == "stream":
        from bench_inference import Streamer, build

        run = Streamer(build("cpu"), height, width, "cpu")
        warmup = 5
    else:
        from bench_training import Trainer, make_batch

        trainer = Trainer("cpu", amp=False)
        batch = make_batch(3, 4, height, width, "cpu")
        run = lambda: trainer.step(batch)  # noqa: E731
        warmup = 2
    for k in range(warmup + count):
        start = time.perf_counter()
        run()
        elapsed = time.perf_counter() - start
        if governor is not None:
            governor.observe(elapsed)
        if k >= warmup:
            times.append(elapsed)
    return {
        "times_s": times,
        "threads_end": torch.get_num_threads(),
        "governor": None if governor is None else governor.history,
    }


# --------------------------------------------------------------------------- parent
def measure(config: str, task: str, size: tuple[int, int], count: int, competitors: int, limit_s: float) -> dict:
    env = {**os.environ, **CONFIGS[config], "PYTHONPATH": f"{REPO / 'bench'}{os.pathsep}{REPO / 'src'}"}
    for key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.pop(key, None)
    busy = [subprocess.Popen([sys.executable, "-c", COMPETITOR.format(seconds=limit_s)]) for _ in range(competitors)]
    try:
        time.sleep(0.5 if competitors else 0.0)  # let the competitors reach full speed
        command = [sys.executable, __file__, "--worker", task, "--size", f"{size[0]}x{size[1]}", "--count", str(count)]
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=limit_s, check=True)
        result = json.loads(done.stdout.strip().splitlines()[-1])
    finally:
        for process in busy:
            process.kill()
            process.wait()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worker", choices=("stream", "train"), help=argparse.SUPPRESS)
    parser.add_argument("--count", type=int, default=20, help=argparse.SUPPRESS)
    parser.add_argument("--size", type=bc.parse_size, default=None)
    parser.add_argument("--stream-size", type=bc.parse_size, default=(128, 128))
    parser.add_argument("--train-size", type=bc.parse_size, default=(64, 64))
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--competitors", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--tasks", nargs="+", default=["stream", "train"], choices=("stream", "train"))
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--limit-s", type=float, default=240.0, help="longest a loaded measurement may take")
    parser.add_argument("--name", default="under_load")
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.size, args.count)))
        return

    machine = bc.machine_info("cpu")
    print(
        f"machine: {bc.describe_cpu(machine)}, {machine['cpus_visible']} CPUs, "
        f"torch {machine['torch']}, load {machine['load_average_start']}",
        flush=True,
    )
    sizes = {"stream": args.stream_size, "train": args.train_size}
    counts = {"stream": args.frames, "train": args.steps}
    cells: dict[str, list[dict]] = {}
    for round_index in range(args.rounds):
        for task in args.tasks:
            for config in args.configs:
                for competitors in args.competitors:
                    key = f"{task}|{config}|{competitors}"
                    result = measure(config, task, sizes[task], counts[task], competitors, args.limit_s)
                    result["load_before"] = bc.load_average()
                    cells.setdefault(key, []).append(result)
                    median = statistics.median(result["times_s"])
                    print(
                        f"round {round_index} {task:6s} {config:14s} competitors {competitors}: median "
                        f"{median * 1000:8.1f} ms, threads at end {result['threads_end']}",
                        flush=True,
                    )

    summary: dict[str, dict] = {}
    print("\n| task | config | " + " | ".join(f"{c} competitors" for c in args.competitors) + " |")
    print("|---|---|" + "---|" * len(args.competitors))
    for task in args.tasks:
        for config in args.configs:
            row = {}
            for competitors in args.competitors:
                pooled = [t for r in cells[f"{task}|{config}|{competitors}"] for t in r["times_s"]]
                row[competitors] = statistics.median(pooled)
            quiet = row.get(0)
            summary[f"{task}|{config}"] = {
                str(c): {"median_s": v, "ratio_to_quiet": v / quiet if quiet else None} for c, v in row.items()
            }
            unit, scale = ("ms", 1000.0) if task == "stream" else ("s", 1.0)
            text = [f"{v * scale:.1f} {unit}" + (f" ({v / quiet:.1f}x)" if quiet and c else "") for c, v in row.items()]
            print(f"| {task} {sizes[task][0]}x{sizes[task][1]} | {config} | " + " | ".join(text) + " |")
    path = bc.write_result(args.name, {"machine": machine, "args": vars(args), "summary": summary, "cells": cells})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
