"""Time the pooled AuSE (AbsRel, RMSE_log, δ<1.25) on a synthetic set of the size of a test set.

Usage: python bench/bench_ause.py [--pixels 30000000] [--name ause]     # -> results/<name>--<machine>.json

Frames are 192×192 (the Mid-Air AuSE resolution, evaluation.md §1); ~15 % of pixels are
invalid. The full Mid-Air AuSE subset is ~8,800 frames × 192² ≈ 324 M pixels; the default
30 M pixels (~900 frames) fits a 24 GB machine shared with other jobs. Time scales as
O(N log N) (three sorts).
"""

from __future__ import annotations

import argparse
import json
import time

import bench_common as bc
import torch

from m4depthu.metrics import SparsificationAuSE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pixels", type=int, default=30_000_000, help="pooled pixels (approx.)")
    ap.add_argument("--size", type=int, default=192, help="frame height = width")
    ap.add_argument("--batch", type=int, default=32, help="frames per update() call")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--name", default="ause", help="suite name of the result file")
    args = ap.parse_args()

    dev = torch.device(args.device)
    gen = torch.Generator(device=dev).manual_seed(0)
    h = w = args.size
    n_frames = max(1, round(args.pixels / (0.85 * h * w)))
    metric = SparsificationAuSE().to(dev)

    t0 = time.perf_counter()
    done = 0
    while done < n_frames:
        b = min(args.batch, n_frames - done)
        g = 1.0 + 79.0 * torch.rand(b, 1, h, w, generator=gen, device=dev)
        e = (g * torch.exp(0.2 * torch.randn(b, 1, h, w, generator=gen, device=dev))).clamp(0.001, 80)
        u = ((e - g).abs() / g) * torch.exp(0.5 * torch.randn(b, 1, h, w, generator=gen, device=dev))
        valid = torch.rand(b, 1, h, w, generator=gen, device=dev) > 0.15
        metric.update(e, g, u, valid)
        done += b
    t_update = time.perf_counter() - t0

    t1 = time.perf_counter()
    out = metric.compute()
    if dev.type == "cuda":
        torch.cuda.synchronize()
    t_compute = time.perf_counter() - t1

    t2 = time.perf_counter()
    curves = metric.sparsification_curves()
    t_curves = time.perf_counter() - t2

    result = {
        "pixels": int(out["AuSE_num_pixels"].item()),
        "frames": n_frames,
        "frame_size": [h, w],
        "update_s": round(t_update, 3),
        "compute_s_all_three_ause": round(t_compute, 3),
        "sparsification_curves_s": round(t_curves, 3),
        "AuSE_AbsRel": out["AuSE_AbsRel"].item(),
        "AuSE_RMSE_log": out["AuSE_RMSE_log"].item(),
        "AuSE_Delta": out["AuSE_Delta"].item(),
        "curve_points": int(curves["AbsRel"]["fraction"].numel()),
        "device": str(dev),
        "machine": bc.machine_info(str(dev)),
    }
    print(f"machine: {bc.describe_cpu(result['machine'])}")
    print(json.dumps({k: v for k, v in result.items() if k != "machine"}, indent=2))
    print(f"wrote {bc.write_result(args.name, result)}")


if __name__ == "__main__":
    main()
