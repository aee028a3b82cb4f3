"""Streaming-inference benchmark of M4DepthU.step (batch 1), e.g.

    python bench/bench_inference.py                       # 384x384, 256x768, 384x512
    python bench/bench_inference.py --sizes 384x384 --frames 10 --profile
    python bench/bench_inference.py --device cuda --amp   # on a GPU machine (bench/gpu_check.sh)

Per size: time per continuation frame (median, p10, p90 over --frames frames after 2 warm-up
frames; the first frame of a trajectory skips the refiners and is not timed), peak RSS (CPU) or
torch.cuda.max_memory_allocated (GPU), FLOPs per frame (torch.utils.flop_counter: convolutions and
matmuls only), achieved GFLOP/s and its fraction of the machine's own float32 matmul ceiling
measured in the same run. --profile adds a per-part breakdown (encoder, per level: virtual camera,
PSCV, SNCV, temporal prior + reprojection, concatenation, refiner, rest) with manual timers;
--ab an interleaved before/after comparison of the optimisations (docs/performance.md).
Writes results/<--name>--<machine>.json. The weights are random (seed 0): the cost does not depend on them.
"""

from __future__ import annotations

import argparse
import contextlib
import time
from collections import defaultdict

import bench_common as bc
import torch

import m4depthu.model.level as level_module
from m4depthu.model import M4DepthU
from m4depthu.model.fast_paths import fast_paths  # noqa: E402
from m4depthu.model.stream import FRAME_KEYS, DepthStream


def motion(height: int, width: int, device: str):
    rotation = torch.tensor([[0.9998, 0.01, 0.015, 0.005]], device=device)
    rotation = rotation / rotation.norm()
    translation = torch.tensor([[0.05, -0.02, 0.5]], device=device)
    focal = torch.tensor([[width * 0.5, width * 0.5]], device=device)
    principal = torch.tensor([[width * 0.5, height * 0.5]], device=device)
    return rotation, translation, focal, principal


def test_frame(t: int, height: int, width: int, device: str) -> torch.Tensor:
    """A smooth, moving, colourful synthetic frame (1, 3, H, W) in [0.15, 0.85]."""
    y, x = torch.meshgrid(
        torch.arange(height, dtype=torch.float32), torch.arange(width, dtype=torch.float32), indexing="ij"
    )
    channels = [
        0.5 + 0.35 * torch.sin(0.11 * (x + 3 * t) * (1 + 0.2 * c) + 0.07 * y) * torch.cos(0.05 * y - 0.3 * c)
        for c in range(3)
    ]
    return torch.stack(channels).unsqueeze(0).to(device)


def build(device: str) -> M4DepthU:
    torch.manual_seed(0)
    return M4DepthU().to(device).eval()


class Streamer:
    """Feeds a sequence of synthetic frames through a ``DepthStream`` (``net.step``, state kept)."""

    def __init__(self, net: M4DepthU, height: int, width: int, device: str, amp: bool = False, pool: int = 4) -> None:
        self.net, self.device, self.amp = net, device, amp
        self.motion = motion(height, width, device)
        self.frames = [test_frame(t, height, width, device) for t in range(pool)]
        self.stream = DepthStream(net)
        self.t = 0

    def autocast(self):
        if not self.amp:
            return contextlib.nullcontext()
        dtype = torch.float16 if self.device == "cuda" else torch.bfloat16
        return torch.autocast(self.device, dtype=dtype)

    def __call__(self, _=None):
        image = self.frames[self.t % len(self.frames)]
        with torch.inference_mode(), self.autocast():
            out, _ = self.stream.step(dict(zip(FRAME_KEYS, (image, *self.motion))))
        self.t += 1
        return out


class PartTimer:
    """Manual per-part timers: wraps the functions DecoderLevel calls and the encoder/refiner
    forwards. Times are inclusive; a part nested in another part is not counted twice."""

    PARTS = {
        "virtual_camera": "virtual_camera",
        "parallax_sweeping_cost_volume": "pscv",
        "spatial_neighbourhood_cost_volume": "sncv",
        "previous_depth_to_parallax": "temporal_prior",
        "reproject": "reproject",
        "parallax_to_depth": "depth_conversion",
        "upsample_legacy_bilinear": "upsample_priors",
    }

    def __init__(self, net: M4DepthU, device: str) -> None:
        self.net, self.device = net, device
        self.totals: dict[str, float] = defaultdict(float)
        self.level: int | None = None
        self.depth = 0
        self._undo: list = []

    def _sync(self):
        bc.synchronize(self.device)

    def _timed(self, fn, name):
        def wrapper(*args, **kwargs):
            if self.depth > 0 or self.level is None:
                return fn(*args, **kwargs)
            self.depth += 1
            self._sync()
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self._sync()
                self.totals[f"L{self.level}.{name}"] += time.perf_counter() - t0
                self.depth -= 1

        return wrapper

    def __enter__(self):
        for attr, name in self.PARTS.items():
            original = getattr(level_module, attr)
            setattr(level_module, attr, self._timed(original, name))
            self._undo.append((level_module, attr, original))
        original_cat = torch.cat
        torch.cat = self._timed(original_cat, "cat")
        self._undo.append((torch, "cat", original_cat))
        for index, lvl in enumerate(self.net.levels, start=1):
            original = lvl.refiner.forward
            lvl.refiner.forward = self._timed(original, "refiner")
            self._undo.append((lvl.refiner, "forward", None))
            lvl_forward = lvl.forward

            def level_forward(*args, _f=lvl_forward, _i=index, **kwargs):
                self._sync()
                self.level, t0 = _i, time.perf_counter()
                try:
                    return _f(*args, **kwargs)
                finally:
                    self._sync()
                    self.totals[f"L{_i}.total"] += time.perf_counter() - t0
                    self.level = None

            lvl.forward = level_forward
            self._undo.append((lvl, "forward", None))
        enc_forward = self.net.encode

        def encode(*args, **kwargs):
            self._sync()
            t0 = time.perf_counter()
            out = enc_forward(*args, **kwargs)
            self._sync()
            self.totals["encoder+normalise"] += time.perf_counter() - t0
            return out

        self.net.encode = encode
        self._undo.append((self.net, "encode", None))
        return self

    def __exit__(self, *exc):
        for obj, attr, original in reversed(self._undo):
            if original is None:
                delattr(obj, attr)  # instance attribute shadowing the class method
            else:
                setattr(obj, attr, original)
        self._undo.clear()


def profile(net: M4DepthU, height: int, width: int, device: str, frames: int) -> dict:
    streamer = Streamer(net, height, width, device)
    streamer()
    streamer()
    timer = PartTimer(net, device)
    bc.synchronize(device)
    t0 = time.perf_counter()
    with timer:
        for _ in range(frames):
            streamer()
    bc.synchronize(device)
    wall = (time.perf_counter() - t0) / frames
    parts = {k: v / frames for k, v in sorted(timer.totals.items())}
    for level in range(1, net.config.levels + 1):
        total = parts.get(f"L{level}.total", 0.0)
        inner = sum(v for k, v in parts.items() if k.startswith(f"L{level}.") and not k.endswith(".total"))
        parts[f"L{level}.rest"] = total - inner
    accounted = parts.get("encoder+normalise", 0.0) + sum(
        parts.get(f"L{level}.total", 0.0) for level in range(1, net.config.levels + 1)
    )
    parts["step_rest (state, full-res outputs)"] = wall - accounted
    return {"seconds_per_frame_with_timers": wall, "parts_seconds": parts}


@contextlib.contextmanager
def variant(name: str):
    """Switch the network to one of the A/B variants, each adding one optimisation:
    "before" (stacked SNCV, NCHW refiner, separate LeakyReLU), "sncv" (new SNCV),
    "channels_last" (+ channels-last refiner on CPU), "current" (+ conv/LeakyReLU fused on CPU)."""
    with fast_paths(
        sncv_shifted_products=name != "before",
        refiner_channels_last_on_cpu=name not in ("before", "sncv"),
        fuse_on_cpu=name not in ("before", "sncv", "channels_last"),
    ):
        yield


def ab(
    net: M4DepthU,
    height: int,
    width: int,
    device: str,
    frames: int,
    names=("before", "sncv", "channels_last", "current"),
) -> dict:
    """Interleaved A/B timing: one frame of each variant in turn (own streaming state each), so
    that a change of machine load hits all variants alike."""
    streams = {}
    for name in names:
        with variant(name):
            streams[name] = Streamer(net, height, width, device)
            streams[name]()
            streams[name]()
    samples = {name: [] for name in names}
    for _ in range(frames):
        for name in names:
            with variant(name):
                samples[name] += bc.time_calls(streams[name], 1, warmup=0, device=device)
    return {name: bc.quantiles(v) for name, v in samples.items()}


def conv_flops_by_level(net: M4DepthU, streamer: Streamer) -> dict:
    """Conv FLOPs of one continuation frame split into encoder and each level's refiner."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        streamer()
    counts = counter.get_flop_counts()
    out = {}
    for key, ops in counts.items():
        if key == "Global":
            continue
        total = float(sum(ops.values()))
        if key.endswith("encoder") or key.endswith("refiner"):
            out[key] = total
    return out


def bench_size(net: M4DepthU, height: int, width: int, device: str, frames: int, amp: bool) -> dict:
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    reset = bc.reset_peak_rss() if device == "cpu" else False
    streamer = Streamer(net, height, width, device, amp=amp)
    times = bc.time_calls(streamer, frames, warmup=2, device=device)  # warm-up: frame 0 (prior) + frame 1
    stats = bc.quantiles(times)
    result = {"size": f"{height}x{width}", "amp": amp, "seconds": stats, "load_average": bc.load_average()}
    if device == "cuda":
        result["max_memory_allocated_mb"] = torch.cuda.max_memory_allocated() / 2**20
    else:
        result["peak_rss_mb"] = bc.peak_rss_mb()
        result["peak_rss_is_per_size"] = reset
    total, per_op = bc.count_flops(streamer)
    conv = sum(v for k, v in per_op.items() if "convolution" in k)
    result["gflop_per_frame"] = total / 1e9
    result["conv_gflop_per_frame"] = conv / 1e9
    result["gflop_per_op"] = {k: v / 1e9 for k, v in per_op.items()}
    result["achieved_gflops"] = total / stats["median"] / 1e9
    try:
        result["conv_gflop_by_module"] = {k: v / 1e9 for k, v in conv_flops_by_level(net, streamer).items()}
    except Exception as error:  # noqa: BLE001 - informative extra only
        result["conv_gflop_by_module"] = f"unavailable: {error}"
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", nargs="+", default=["384x384", "256x768", "384x512"])
    parser.add_argument("--frames", type=int, default=10, help="timed frames per size (after 2 warm-up frames)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--amp", action="store_true", help="also run under autocast (fp16 on CUDA, bf16 on CPU)")
    parser.add_argument("--profile", action="store_true", help="per-part breakdown at the first size")
    parser.add_argument("--profile-frames", type=int, default=5)
    parser.add_argument(
        "--ab", action="store_true", help="interleaved before/after A/B of the optimisations at the first size"
    )
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: as given)")
    parser.add_argument("--name", default=None, help="results/<name>--<machine>.json (default inference_<device>)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = args.device
    net = build(device)
    report = {"machine": bc.machine_info(device), "ceiling_before": bc.matmul_ceiling(device=device), "results": []}
    print(
        f"machine: {bc.describe_cpu(report['machine'])}, {report['machine']['cpus_visible']} CPUs, "
        f"torch threads {report['machine']['torch_threads']}, load {report['machine']['load_average_start']}"
    )
    print(f"float32 matmul ceiling (2048^3, median): {report['ceiling_before']['gflops_median']:.1f} GFLOP/s")
    for size in args.sizes:
        height, width = bc.parse_size(size)
        for amp in [False, True] if args.amp else [False]:
            result = bench_size(net, height, width, device, args.frames, amp)
            report["results"].append(result)
            print(
                f"{size}{' amp' if amp else ''}: median {result['seconds']['median'] * 1e3:.0f} ms/frame "
                f"(p10 {result['seconds']['p10'] * 1e3:.0f}, p90 {result['seconds']['p90'] * 1e3:.0f}), "
                f"{result['gflop_per_frame']:.1f} GFLOP/frame, load {result['load_average']}"
            )
    report["ceiling_after"] = bc.matmul_ceiling(device=device)
    if args.amp:
        report["ceiling_half"] = bc.matmul_ceiling(
            device=device, dtype=torch.float16 if device == "cuda" else torch.bfloat16
        )
    ceiling = max(report["ceiling_before"]["gflops_median"], report["ceiling_after"]["gflops_median"])
    best = max(report["ceiling_before"]["gflops_best"], report["ceiling_after"]["gflops_best"])
    report["ceiling_gflops"] = ceiling
    report["ceiling_gflops_best"] = best
    print()
    print(
        f"{'size':<10} {'amp':<4} {'median ms':>9} {'p10':>6} {'p90':>6} {'GFLOP':>6} {'conv':>6} {'GFLOP/s':>8} "
        f"{'%ceil':>6} {'floor ms':>8} {'mem MB':>7}  load"
    )
    for r in report["results"]:
        r["fraction_of_ceiling"] = r["achieved_gflops"] / ceiling
        r["fraction_of_best_ceiling"] = r["achieved_gflops"] / best
        r["floor_seconds_at_ceiling"] = r["gflop_per_frame"] / ceiling
        r["floor_seconds_at_best_ceiling"] = r["gflop_per_frame"] / best
        mem = r.get("max_memory_allocated_mb", r.get("peak_rss_mb"))
        print(
            f"{r['size']:<10} {str(r['amp'])[0]:<4} "
            f"{r['seconds']['median'] * 1e3:9.0f} {r['seconds']['p10'] * 1e3:6.0f} "
            f"{r['seconds']['p90'] * 1e3:6.0f} {r['gflop_per_frame']:6.1f} {r['conv_gflop_per_frame']:6.1f} "
            f"{r['achieved_gflops']:8.1f} {100 * r['fraction_of_ceiling']:5.0f}% "
            f"{1e3 * r['floor_seconds_at_ceiling']:8.0f} {mem:7.0f}  {r['load_average']}"
        )
    print(
        f"ceiling (median of 10): before {report['ceiling_before']['gflops_median']:.1f}, "
        f"after {report['ceiling_after']['gflops_median']:.1f} GFLOP/s; "
        f"best single product {best:.1f} GFLOP/s (floor at best: "
        f"{1e3 * report['results'][0]['floor_seconds_at_best_ceiling']:.0f} "
        f"ms/frame at {report['results'][0]['size']})"
    )
    if "ceiling_half" in report:
        print(
            f"half-precision ({report['ceiling_half']['dtype']}) matmul ceiling: median "
            f"{report['ceiling_half']['gflops_median']:.1f}, best {report['ceiling_half']['gflops_best']:.1f} GFLOP/s"
        )
    if args.profile:
        height, width = bc.parse_size(args.sizes[0])
        report["profile"] = profile(net, height, width, device, args.profile_frames)
        report["profile"]["size"] = args.sizes[0]
        report["profile"]["load_average"] = bc.load_average()
        print(
            f"\nper-part profile at {args.sizes[0]} ({args.profile_frames} frames, "
            f"{report['profile']['seconds_per_frame_with_timers'] * 1e3:.0f} "
            f"ms/frame with timers, load {report['profile']['load_average']}):"
        )
        for k, v in report["profile"]["parts_seconds"].items():
            print(f"  {k:<40} {v * 1e3:8.1f} ms")
    if args.ab:
        height, width = bc.parse_size(args.sizes[0])
        report["ab"] = {
            "size": args.sizes[0],
            "seconds": ab(net, height, width, device, args.frames),
            "load_average": bc.load_average(),
        }
        print(
            f"\nA/B at {args.sizes[0]} (interleaved, {args.frames} frames each, load {report['ab']['load_average']}):"
        )
        for name, q in report["ab"]["seconds"].items():
            print(
                f"  {name:<8} median {q['median'] * 1e3:6.0f} ms  p10 {q['p10'] * 1e3:6.0f} "
                f" p90 {q['p90'] * 1e3:6.0f}  min {q['min'] * 1e3:6.0f}"
            )
    path = bc.write_result(args.name or f"inference_{device}", report)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
