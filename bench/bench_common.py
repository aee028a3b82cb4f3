"""Shared helpers of the performance benches: the machine's own float32 ceiling, timers,
peak memory, machine description and JSON output (bench/results/<name>.json).

The machine may be shared with other jobs: every result carries the load average, and all
timings are medians (with p10/p90 spread) so that a noisy neighbour shows as spread.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import resource
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch

RESULTS = Path(__file__).resolve().parent / "results"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


#: CPU features that decide which fast path pays (vector width, bf16/int8 dot products, AMX).
INTERESTING_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "avx_vnni", "amx_tile", "amx_bf16", "amx_int8")


def cpu_flags() -> list[str]:
    """The :data:`INTERESTING_FLAGS` this CPU has (from /proc/cpuinfo; empty where unreadable)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                present = set(line.split(":", 1)[1].split())
                return [f for f in INTERESTING_FLAGS if f in present]
    except OSError:
        pass
    return []


def describe_cpu(info: dict) -> str:
    """``"<model> [avx2 avx512f ...]"`` of a :func:`machine_info` dict, for every bench's first line."""
    return f"{info['cpu_model']} [{' '.join(info.get('cpu_flags') or ['flags unknown'])}]"


def load_average() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def machine_info(device: str = "cpu") -> dict:
    info = {
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu_model": cpu_model(),
        "cpu_flags": cpu_flags(),
        "cpus_visible": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "mkldnn": torch.backends.mkldnn.is_available(),
        "cpu_capability": getattr(torch.backends.cpu, "get_cpu_capability", lambda: "?")(),
        "load_average_start": load_average(),
        "device": device,
    }
    if device == "cuda" and torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(0)
        info["tf32_matmul"] = torch.backends.cuda.matmul.allow_tf32
        info["tf32_cudnn"] = torch.backends.cudnn.allow_tf32
        info["cudnn_benchmark"] = torch.backends.cudnn.benchmark
    return info


def quantiles(samples: list[float]) -> dict:
    """Median, p10, p90, min of a list of seconds."""
    xs = sorted(samples)
    n = len(xs)

    def q(p: float) -> float:
        if n == 1:
            return xs[0]
        k = p * (n - 1)
        lo = int(k)
        hi = min(lo + 1, n - 1)
        return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)

    return {"median": statistics.median(xs), "p10": q(0.1), "p90": q(0.9), "min": xs[0], "n": n}


def synchronize(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


def time_calls(fn: Callable[[int], object], repeats: int, warmup: int = 2, device: str = "cpu") -> list[float]:
    """Run ``fn(i)`` warmup + repeats times; seconds of each timed call. On CUDA the time comes
    from CUDA events around the call, after a synchronisation."""
    for i in range(warmup):
        fn(i)
    synchronize(device)
    times = []
    for i in range(warmup, warmup + repeats):
        if device == "cuda":
            start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            start.record()
            fn(i)
            end.record()
            torch.cuda.synchronize()
            times.append(start.elapsed_time(end) / 1000.0)
        else:
            t0 = time.perf_counter()
            fn(i)
            times.append(time.perf_counter() - t0)
    return times


def matmul_ceiling(n: int | None = None, repeats: int = 10, device: str = "cpu", dtype: torch.dtype = torch.float32) -> dict:
    """The machine's own dense-matmul throughput (FLOP/s), measured now: median of ``repeats``
    n x n @ n x n products (2 n^3 FLOP each) with the current thread setting (n = 2048 on CPU,
    8192 on CUDA). "gflops_best" (fastest product) is the uncontended hardware figure on a shared
    machine, "gflops_median" what the bench could get while it ran."""
    n = n or (8192 if device == "cuda" else 2048)
    a = torch.randn(n, n, device=device, dtype=dtype)
    b = torch.randn(n, n, device=device, dtype=dtype)
    out = torch.empty(n, n, device=device, dtype=dtype)
    times = time_calls(lambda _: torch.mm(a, b, out=out), repeats, warmup=2, device=device)
    stats = quantiles(times)
    flop = 2.0 * n**3
    return {
        "n": n,
        "dtype": str(dtype).replace("torch.", ""),
        "gflops_median": flop / stats["median"] / 1e9,
        "gflops_best": flop / stats["min"] / 1e9,
        "seconds": stats,
        "load_average": load_average(),
    }


def reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS counter of this process (Linux: clear_refs 5). False if unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def peak_rss_mb() -> float:
    """Peak resident set size (MB): VmHWM (resettable), else ru_maxrss (process lifetime)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def count_flops(fn: Callable[[], object]) -> tuple[float, dict]:
    """FLOPs of one call of ``fn`` with torch.utils.flop_counter (convs, matmuls; elementwise ops
    are not counted). Returns (total, {op name: flops})."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    per_op = {str(k): float(v) for k, v in counter.get_flop_counts().get("Global", {}).items()}
    return float(counter.get_total_flops()), per_op


def write_json(name: str, payload: dict) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    payload = dict(payload)
    payload.setdefault("load_average_end", load_average())
    path.write_text(json.dumps(payload, indent=2, default=str) + "\n")
    return path


def parse_size(text: str) -> tuple[int, int]:
    h, w = text.lower().split("x")
    return int(h), int(w)
