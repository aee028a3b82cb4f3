"""Training-step benchmark: forward over a (B, T) sequence + RelativeParallaxLoss + backward +
Adam step, e.g.

    python bench/bench_training.py                         # 384x384, seq 4, batch 1 and 3
    python bench/bench_training.py --size 128x128 --iterations 3
    python bench/bench_training.py --device cuda --amp     # on a GPU machine (bench/gpu_check.sh)

Per batch size: seconds per optimizer step (median, p10, p90 over --iterations after --warmup),
split into forward+loss and backward+step, samples/s, peak RSS (CPU) or max_memory_allocated
(GPU), FLOPs per step (flop_counter: forward + backward convolutions/matmuls) and the achieved
fraction of the machine's float32 matmul ceiling measured in the same run.
Writes results/<--name>--<machine>.json. Synthetic data (smooth frames, a planar-ish depth map).
"""

from __future__ import annotations

import argparse
import contextlib
import time

import bench_common as bc
import torch
from bench_inference import motion, test_frame

from m4depthu.losses import RelativeParallaxLoss
from m4depthu.model import M4DepthU
from m4depthu.model.fast_paths import fast_paths  # noqa: E402


def make_batch(batch: int, frames: int, height: int, width: int, device: str) -> dict:
    rotation, translation, focal, principal = motion(height, width, device)
    images = torch.stack(
        [torch.cat([test_frame(t + 7 * b, height, width, device) for t in range(frames)]) for b in range(batch)]
    )
    rows = torch.linspace(0, 1, height, device=device).view(1, 1, 1, height, 1)
    cols = torch.linspace(0, 1, width, device=device).view(1, 1, 1, 1, width)
    depth = (5.0 + 40.0 * rows + 3.0 * torch.sin(6.0 * cols)).expand(batch, frames, 1, height, width).contiguous()
    return {
        "image": images,
        "depth": depth,
        "rotation": rotation.expand(batch, frames, 4).contiguous(),
        "translation": translation.expand(batch, frames, 3).contiguous(),
        "focal": focal.expand(batch, 2).contiguous(),
        "principal": principal.expand(batch, 2).contiguous(),
        "new_traj": torch.zeros(batch, frames, dtype=torch.bool, device=device),
    }


class Trainer:
    def __init__(self, device: str, amp: bool) -> None:
        torch.manual_seed(0)
        self.device, self.amp = device, amp
        self.net = M4DepthU().to(device).train()
        self.loss = RelativeParallaxLoss()
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=1e-4, eps=1e-7)
        self.scaler = torch.amp.GradScaler(device) if amp and device == "cuda" else None
        self.split: list[tuple[float, float]] = []

    def autocast(self):
        if not self.amp:
            return contextlib.nullcontext()
        return torch.autocast(self.device, dtype=torch.float16 if self.device == "cuda" else torch.bfloat16)

    def forward_loss(self, batch: dict) -> torch.Tensor:
        with self.autocast():
            outputs = self.net(
                batch["image"],
                batch["rotation"],
                batch["translation"],
                batch["focal"],
                batch["principal"],
                batch["new_traj"],
            )
        return self.loss(outputs, batch)["loss"]

    def step(self, batch: dict) -> None:
        t0 = time.perf_counter()
        self.optimizer.zero_grad(set_to_none=True)
        loss = self.forward_loss(batch)
        bc.synchronize(self.device)
        t1 = time.perf_counter()
        if self.scaler is not None:
            self.scaler.scale(loss).backward()
            self.scaler.step(self.optimizer)
            self.scaler.update()
        else:
            loss.backward()
            self.optimizer.step()
        bc.synchronize(self.device)
        self.split.append((t1 - t0, time.perf_counter() - t1))


def bench(
    batch_size: int, frames: int, height: int, width: int, device: str, iterations: int, warmup: int, amp: bool
) -> dict:
    if device == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()
    reset = bc.reset_peak_rss() if device == "cpu" else False
    trainer = Trainer(device, amp)
    batch = make_batch(batch_size, frames, height, width, device)
    times = bc.time_calls(lambda _: trainer.step(batch), iterations, warmup=warmup, device=device)
    timed = trainer.split[warmup:]
    stats = bc.quantiles(times)
    result = {
        "batch": batch_size,
        "frames": frames,
        "size": f"{height}x{width}",
        "amp": amp,
        "seconds_per_step": stats,
        "forward_loss_seconds_median": bc.quantiles([a for a, _ in timed])["median"],
        "backward_adam_seconds_median": bc.quantiles([b for _, b in timed])["median"],
        "samples_per_second": batch_size / stats["median"],
        "load_average": bc.load_average(),
    }
    if device == "cuda":
        result["max_memory_allocated_mb"] = torch.cuda.max_memory_allocated() / 2**20
    else:
        result["peak_rss_mb"] = bc.peak_rss_mb()
        result["peak_rss_is_per_run"] = reset

    def one_step():
        trainer.optimizer.zero_grad(set_to_none=True)
        trainer.forward_loss(batch).backward()

    total, _ = bc.count_flops(one_step)
    result["gflop_per_step"] = total / 1e9
    result["achieved_gflops"] = total / stats["median"] / 1e9
    return result


# A/B variants of the training step, each adding one optimisation to the previous one:
# (SNCV backward, PSCV correlation backward, channels-last encoder, DINL backward).
AB_VARIANTS = {
    "before": (False, False, False, False),
    "+sncv_backward": (True, False, False, False),
    "+pscv_backward": (True, True, False, False),
    "+encoder_channels_last": (True, True, True, False),
    "current": (True, True, True, True),
}


@contextlib.contextmanager
def training_variant(name: str):
    sncv, pscv, channels_last, dinl = AB_VARIANTS[name]
    with fast_paths(
        sncv_custom_backward=sncv,
        pscv_custom_backward=pscv,
        train_channels_last_on_cpu=channels_last,
        dinl_custom_backward=dinl,
    ):
        yield


def ab(batch_size: int, frames: int, height: int, width: int, iterations: int, names=tuple(AB_VARIANTS)) -> dict:
    """Interleaved A/B on CPU: one optimizer step of each variant in turn (``AB_VARIANTS``), each
    on its own copy of the network, so that a change of machine load hits all alike."""
    trainers = {name: Trainer("cpu", False) for name in names}
    batch = make_batch(batch_size, frames, height, width, "cpu")
    samples: dict[str, list[float]] = {name: [] for name in names}
    for step in range(iterations + 1):
        for name in names:
            with training_variant(name):
                t0 = time.perf_counter()
                trainers[name].step(batch)
                if step:  # the first step of each is warm-up
                    samples[name].append(time.perf_counter() - t0)
    return {
        "batch": batch_size,
        "size": f"{height}x{width}",
        "seconds_per_step": {k: bc.quantiles(v) for k, v in samples.items()},
        "load_average": bc.load_average(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", default="384x384")
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 3])
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--amp", action="store_true", help="also run under autocast (fp16 + GradScaler on CUDA, bf16 on CPU)"
    )
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--name", default=None, help="results/<name>--<machine>.json (default training_<device>)")
    parser.add_argument(
        "--keep-freed-memory",
        action="store_true",
        help="m4depthu.training.host_memory.keep_freed_memory() first, as train.py does (compare in separate "
        "processes)",
    )
    parser.add_argument(
        "--ab", action="store_true", help="interleaved A/B of the training-step optimisations (CPU, first batch size)"
    )
    args = parser.parse_args()
    if args.keep_freed_memory:
        from m4depthu.training.host_memory import keep_freed_memory

        print(f"keep_freed_memory: {keep_freed_memory()}")
    if args.threads:
        torch.set_num_threads(args.threads)
    height, width = bc.parse_size(args.size)
    report = {
        "keep_freed_memory": args.keep_freed_memory,
        "machine": bc.machine_info(args.device),
        "ceiling_before": bc.matmul_ceiling(device=args.device),
        "results": [],
    }
    print(
        f"machine: {bc.describe_cpu(report['machine'])}, torch threads "
        f"{report['machine']['torch_threads']}, load {report['machine']['load_average_start']}"
    )
    print(f"float32 matmul ceiling: {report['ceiling_before']['gflops_median']:.1f} GFLOP/s")
    for batch_size in args.batches:
        for amp in [False, True] if args.amp else [False]:
            r = bench(batch_size, args.frames, height, width, args.device, args.iterations, args.warmup, amp)
            report["results"].append(r)
            print(
                f"batch {batch_size}{' amp' if amp else ''}: "
                f"{r['seconds_per_step']['median']:.2f} s/step, load {r['load_average']}"
            )
    report["ceiling_after"] = bc.matmul_ceiling(device=args.device)
    ceiling = max(report["ceiling_before"]["gflops_median"], report["ceiling_after"]["gflops_median"])
    report["ceiling_gflops"] = ceiling
    report["ceiling_gflops_best"] = max(report["ceiling_before"]["gflops_best"], report["ceiling_after"]["gflops_best"])
    print()
    print(
        f"{'size':<9} {'B':>2} {'T':>2} {'amp':<4} {'s/step':>7} {'p10':>6} {'p90':>6} {'fwd+loss':>8} "
        f"{'bwd+adam':>8} {'smp/s':>6} {'GFLOP':>7} {'%ceil':>6} {'mem MB':>7}  load"
    )
    for r in report["results"]:
        r["fraction_of_ceiling"] = r["achieved_gflops"] / ceiling
        s = r["seconds_per_step"]
        mem = r.get("max_memory_allocated_mb", r.get("peak_rss_mb"))
        print(
            f"{r['size']:<9} {r['batch']:>2} {r['frames']:>2} {str(r['amp'])[0]:<4} "
            f"{s['median']:7.2f} {s['p10']:6.2f} {s['p90']:6.2f} "
            f"{r['forward_loss_seconds_median']:8.2f} "
            f"{r['backward_adam_seconds_median']:8.2f} {r['samples_per_second']:6.2f} "
            f"{r['gflop_per_step']:7.1f} {100 * r['fraction_of_ceiling']:5.0f}% {mem:7.0f}  {r['load_average']}"
        )
    print(
        f"ceiling (median): before {report['ceiling_before']['gflops_median']:.1f}, after "
        f"{report['ceiling_after']['gflops_median']:.1f} GFLOP/s; best {report['ceiling_gflops_best']:.1f}"
    )
    if args.ab:
        report["ab"] = ab(args.batches[0], args.frames, height, width, args.iterations)
        print(
            f"\nA/B, batch {args.batches[0]}, {args.size} (interleaved, "
            f"{args.iterations} steps each, load {report['ab']['load_average']}):"
        )
        for name, q in report["ab"]["seconds_per_step"].items():
            print(
                f"  {name:<24} median {q['median']:6.2f} s  p10 "
                f"{q['p10']:6.2f}  p90 {q['p90']:6.2f}  min {q['min']:6.2f} s"
            )
    path = bc.write_result(args.name or f"training_{args.device}", report)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
