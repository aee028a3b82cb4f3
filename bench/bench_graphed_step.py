"""Streaming with ``GraphedStep`` (static buffers, CUDA graphs on a GPU) against the eager ``step``.

    python bench/bench_graphed_step.py --device cuda --size 384x384 --frames 60   # bench/gpu_check.sh
    python bench/bench_graphed_step.py --size 64x64 --frames 8                     # CPU dry run

Streams the same frames through both (a trajectory start at frame 0 and at the middle), reports the
largest difference of every output map (a graph replays the same kernels: expected 0, or float
noise where cuDNN picks other algorithms), whether graphs were captured, and the median time per
frame of each, interleaved in rounds (wall time between two synchronisations on a GPU). Writes
results/<--name>--<machine>.json with the machine.
"""

from __future__ import annotations

import argparse
import statistics
import time

import bench_common as bc
import torch
from bench_inference import build, motion, test_frame

from m4depthu.model.graphed_step import GraphedStep


def stream(step, frames, rot, trans, focal, principal, device: str) -> tuple[list[dict], list[float]]:
    outputs, times, state = [], [], None
    for t, image in enumerate(frames):
        new_traj = t in (0, len(frames) // 2)
        bc.synchronize(device)
        start = time.perf_counter()
        out, state = step(image, rot, trans, focal, principal, new_traj, None if new_traj else state)
        bc.synchronize(device)
        times.append(time.perf_counter() - start)
        outputs.append({k: v.clone() for k, v in out.items()})
    return outputs, times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--size", type=bc.parse_size, default=(384, 384))
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--name", default="graphed_step")
    args = parser.parse_args()
    height, width = args.size
    net = build(args.device)
    rot, trans, focal, principal = motion(height, width, args.device)
    frames = [test_frame(t, height, width, args.device) for t in range(args.frames)]
    graphed = GraphedStep(net)
    eager_step = torch.inference_mode()(net.step)
    differences: dict[str, float] = {}
    timings: dict[str, list[float]] = {"eager": [], "graphed": []}
    for _ in range(args.rounds):
        eager_out, eager_t = stream(eager_step, frames, rot, trans, focal, principal, args.device)
        graphed_out, graphed_t = stream(graphed, frames, rot, trans, focal, principal, args.device)
        steady = [t for t in range(args.frames) if t not in (0, 1, args.frames // 2, args.frames // 2 + 1)]
        timings["eager"] += [eager_t[t] for t in steady]
        timings["graphed"] += [graphed_t[t] for t in steady]
        for a, b in zip(eager_out, graphed_out):
            for key in a:
                differences[key] = max(differences.get(key, 0.0), float((a[key] - b[key]).abs().max()))
    result = {
        "machine": bc.machine_info(args.device),
        "size": [height, width],
        "frames": args.frames,
        "graphed": graphed.graphed,
        "max_abs_difference": differences,
        "ms_per_frame": {k: bc.quantiles([1000 * t for t in v]) for k, v in timings.items()},
    }
    medians = {k: statistics.median(v) * 1000 for k, v in timings.items()}
    print(
        f"{args.device} {height}x{width}: graphs captured {graphed.graphed}; eager {medians['eager']:.2f} ms, "
        f"graphed {medians['graphed']:.2f} ms per frame (median of steady frames)"
    )
    print("max |eager - graphed|:", {k: f"{v:.3g}" for k, v in differences.items()})
    print("wrote", bc.write_result(args.name, result))


if __name__ == "__main__":
    main()
