"""Alternatives for the small maps of the 64x64 default run, measured against the code's paths.

    python bench/studies/bench_small_map_alternatives.py

At 64x64 the decoder's maps are 32x32 ... 1x1 and a training step is overhead-bound. Two
formulations that issue fewer operators were candidates; this prints, per level size of the
default run (batch 3), forward + backward milliseconds (median of 12 after warm-up, two
alternated rounds) and the largest difference to the code's path:

* SNCV: the code's 25 windowed shifted products with its hand-written backward, against
  ``unfold`` (im2col of the 7x7 neighbourhood, autograd) and a strided 49-offset view with a
  hand-written backward (``fold`` for the transposed term);
* a 3x3 convolution (padding 1) on maps of 1-8 px, against im2col + matmul (1x1: the centre tap).

Nothing is asserted; the verdict is in docs/performance.md ("The default run's 64x64 step").
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/: bench_common and the maintained benches
import bench_common as bc
from m4depthu.model.cost_volumes import spatial_neighbourhood_cost_volume


def unfold_sncv(f: torch.Tensor, groups: int, r: int = 3) -> torch.Tensor:
    b, c, h, w = f.shape
    s = 2 * r + 1
    cols = F.unfold(f, s, padding=r).view(b, c, s * s, h, w)
    pre = (cols * f.unsqueeze(2)).view(b, groups, c // groups, s * s, h, w).mean(2)
    return F.leaky_relu(pre.transpose(1, 2).reshape(b, s * s * groups, h, w), 0.1)


def _neighbourhood(f: torch.Tensor, r: int) -> torch.Tensor:
    h, w = f.shape[-2:]
    return F.pad(f, (r, r, r, r)).unfold(2, h, 1).unfold(3, w, 1)  # (B, C, s, s, h, w) view


class _DenseSNCV(torch.autograd.Function):
    @staticmethod
    def forward(ctx, f, groups, r):
        b, c, h, w = f.shape
        s = 2 * r + 1
        pre = (_neighbourhood(f, r) * f[:, :, None, None]).reshape(b, groups, c // groups, s * s, h, w).mean(2)
        ctx.save_for_backward(f, pre)
        ctx.groups, ctx.r = groups, r
        return F.leaky_relu(pre, 0.1).transpose(1, 2)

    @staticmethod
    def backward(ctx, grad_output):
        f, pre = ctx.saved_tensors
        groups, r = ctx.groups, ctx.r
        b, c, h, w = f.shape
        s, cg = 2 * r + 1, c // groups
        go = grad_output.transpose(1, 2)
        g = (torch.where(pre > 0, go, go * 0.1) / cg).unsqueeze(2)
        direct = (g * _neighbourhood(f, r).reshape(b, groups, cg, s * s, h, w)).sum(3)
        cols = (g * f.reshape(b, groups, cg, 1, h, w)).reshape(b, c * s * s, h * w)
        return direct.reshape(b, c, h, w) + F.fold(cols, (h, w), s, padding=r), None, None


def dense_sncv(f: torch.Tensor, groups: int, r: int = 3) -> torch.Tensor:
    b, c, h, w = f.shape
    return _DenseSNCV.apply(f, groups, r).reshape(b, (2 * r + 1) ** 2 * groups, h, w)


def conv3x3(x, w, b):
    return F.conv2d(x, w, b, padding=1)


def conv3x3_as_matmul(x, w, b):
    batch, _, h, width = x.shape
    if h == 1 and width == 1:
        return F.linear(x.flatten(1), w[:, :, 1, 1], b).view(batch, -1, 1, 1)
    return (torch.matmul(w.flatten(1), F.unfold(x, 3, padding=1)) + b.view(1, -1, 1)).view(batch, -1, h, width)


def timed(fn, args, upstream, repeats=12) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn(*args).backward(upstream)
        times.append(time.perf_counter() - start)
    return statistics.median(times[2:]) * 1e3


def compare(label, variants, make_args) -> None:
    args = make_args()
    reference = variants[0][1](*args)
    upstream = torch.randn_like(reference)
    cells = []
    for name, fn in variants:
        diff = (fn(*args) - reference).abs().max().item()
        cells.append((name, diff))
    rounds = {name: [] for name, _ in variants}
    for _ in range(2):
        for name, fn in variants:
            rounds[name].append(timed(fn, args, upstream))
    print(f"{label:32s} " + "  ".join(f"{name} {min(rounds[name]):7.2f} ms (max diff {diff:.0e})" for name, diff in cells))


def main() -> None:
    info = bc.machine_info()
    print(f"machine: {bc.describe_cpu(info)}, torch {info['torch']}, threads {torch.get_num_threads()}, load {info['load_average_start']}")
    torch.manual_seed(0)
    print("SNCV, forward + backward (batch 3)")
    for channels, size, groups in [(16, 32, 1), (32, 16, 2), (64, 8, 2), (96, 4, 4), (128, 2, 4), (192, 1, 8), (16, 64, 1)]:
        make = lambda c=channels, s=size: (torch.randn(3, c, s, s, requires_grad=True),)  # noqa: E731
        compare(f"C={channels} {size}x{size} groups={groups}",
                [("windowed (code)", lambda f, g=groups: spatial_neighbourhood_cost_volume(f, g)),
                 ("unfold", lambda f, g=groups: unfold_sncv(f, g)),
                 ("strided+fold", lambda f, g=groups: dense_sncv(f, g))], make)
    print("3x3 convolution, forward + backward (batch 3)")
    for size, cin, cout in [(1, 472, 128), (1, 128, 128), (2, 240, 128), (4, 240, 128), (8, 124, 128)]:
        make = lambda s=size, i=cin, o=cout: (torch.randn(3, i, s, s, requires_grad=True),  # noqa: E731
                                               torch.randn(o, i, 3, 3, requires_grad=True), torch.randn(o, requires_grad=True))
        compare(f"{cin}->{cout} on {size}x{size}", [("conv2d (code)", conv3x3), ("im2col+matmul", conv3x3_as_matmul)], make)


if __name__ == "__main__":
    main()
