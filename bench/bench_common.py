"""Shared helpers of the maintained benches: the machine's own float32 ceiling, timers, peak
memory, the machine description, and the result files (bench/README.md).

Every result is one JSON file ``<results dir>/<suite>--<machine slug>.json`` (:func:`write_result`)
holding the envelope of bench/results/schema.json: the suite, the machine it ran on (CPU model and
flags, CPUs visible, torch, load average at the start), the command, the creation time and the
bench's own results. The results directory is bench/results, or ``$BENCH_RESULTS_DIR`` where set
(the smoke test writes to a temporary one). All timings are medians with p10/p90 spread, so that
a noisy neighbour shows as spread; they are compared within one file, never across machines.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import re
import resource
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
#: Where maintained benches write (``$BENCH_RESULTS_DIR`` overrides it: :func:`results_dir`).
RESULTS = BENCH / "results"
#: The JSON Schema every result file follows (:func:`validate_result` checks it).
SCHEMA_PATH = RESULTS / "schema.json"
SCHEMA_VERSION = 1
#: Environment variables that change what a bench measures; recorded in the machine block where set.
RECORDED_ENVIRONMENT = ("ONEDNN_MAX_CPU_ISA", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BENCH_SMOKE")


def smoke() -> bool:
    """``$BENCH_SMOKE`` set (tests/test_bench_suite.py): the ceiling is a small product, a check that the
    bench runs and writes a valid file, not a measurement (the variable is recorded in the file)."""
    return bool(os.environ.get("BENCH_SMOKE"))


def results_dir() -> Path:
    """bench/results, or the folder ``$BENCH_RESULTS_DIR`` names."""
    override = os.environ.get("BENCH_RESULTS_DIR")
    return Path(override) if override else RESULTS


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


#: CPU features that decide which fast path pays (vector width, bf16/int8 dot products, AMX).
INTERESTING_FLAGS = (
    "avx2",
    "fma",
    "avx512f",
    "avx512_bf16",
    "avx512_vnni",
    "avx_vnni",
    "amx_tile",
    "amx_bf16",
    "amx_int8",
)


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


def machine_slug(info: dict | None = None) -> str:
    """Short name of the machine in result file names: the CPU model's words without the
    trademark signs, clock and generic words, torch's CPU capability (the vector ISA its kernels
    use: ``avx2``, ``avx512``) and the CPUs visible, e.g. ``"intel-xeon-avx512-2cpu"``,
    ``"amd-epyc-avx2-2cpu"`` (of :func:`machine_info`'s dict, default: this machine). The
    capability tells apart machines whose model string is the same (a Zen 3 and a Zen 4 EPYC)."""
    info = info or {"cpu_model": cpu_model(), "cpus_visible": os.cpu_count(), "cpu_capability": _cpu_capability()}
    model = (info.get("cpu_model") or "unknown-cpu").lower()
    model = re.sub(r"\((r|tm)\)|@.*$|\bprocessor\b|\bcpu\b|\b\d+-core\b|\bwith\b.*$", " ", model)
    words = re.sub(r"[^a-z0-9]+", "-", model).strip("-") or "unknown-cpu"
    capability = re.sub(r"[^a-z0-9]+", "", str(info.get("cpu_capability") or "unknown").lower()) or "unknown"
    return f"{words}-{capability}-{info.get('cpus_visible') or 0}cpu"


def _cpu_capability() -> str:
    return getattr(torch.backends.cpu, "get_cpu_capability", lambda: "unknown")()


def machine_info(device: str = "cpu") -> dict:
    """What the result depends on besides the code: CPU model and flags, CPUs visible, torch and
    its thread count, oneDNN, the load average now, the environment of :data:`RECORDED_ENVIRONMENT`
    (and the GPU on ``device="cuda"``)."""
    info = {
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu_model": cpu_model(),
        "cpu_flags": cpu_flags(),
        "cpus_visible": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "mkldnn": torch.backends.mkldnn.is_available(),
        "cpu_capability": _cpu_capability(),
        "load_average_start": load_average(),
        "device": device,
        "environment": {k: os.environ[k] for k in RECORDED_ENVIRONMENT if k in os.environ},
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


def matmul_ceiling(
    n: int | None = None, repeats: int = 10, device: str = "cpu", dtype: torch.dtype = torch.float32
) -> dict:
    """The machine's own dense-matmul throughput (FLOP/s), measured now: median of ``repeats``
    n x n @ n x n products (2 n^3 FLOP each) with the current thread setting (n = 2048 on CPU,
    8192 on CUDA). "gflops_best" (fastest product) is the uncontended hardware figure on a shared
    machine, "gflops_median" what the bench could get while it ran."""
    n = n or (256 if smoke() else 8192 if device == "cuda" else 2048)
    repeats = min(repeats, 2) if smoke() else repeats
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


def bench_command() -> list[str]:
    """This process's command as run from the repository root: ``["python", "bench/<script>", *args]``."""
    script = Path(sys.argv[0]).resolve()
    try:
        script_text = str(script.relative_to(REPO))
    except ValueError:
        script_text = str(script)
    return ["python", script_text, *sys.argv[1:]]


def result_path(suite: str, machine: dict | None = None, directory: Path | None = None) -> Path:
    """``<directory>/<suite>--<machine slug>.json`` (directory: :func:`results_dir`)."""
    check_suite_name(suite)
    return (directory or results_dir()) / f"{suite}--{machine_slug(machine)}.json"


def check_suite_name(suite: str) -> None:
    """A suite name is letters, digits, ``_ . -`` without ``--`` (which separates the machine slug)."""
    if not re.fullmatch(r"[A-Za-z0-9_.]+(-[A-Za-z0-9_.]+)*", suite):
        raise ValueError(f"suite name {suite!r}: use letters, digits, '_', '.', single '-' (no '--', no '/')")


def make_result(suite: str, results: dict, machine: dict | None = None, command: list[str] | None = None) -> dict:
    """The envelope of one result (bench/results/schema.json) around a bench's own ``results``."""
    check_suite_name(suite)
    return {
        "suite": suite,
        "schema_version": SCHEMA_VERSION,
        "machine": machine if machine is not None else machine_info(),
        "command": command if command is not None else bench_command(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "load_average_end": load_average(),
        "results": results,
    }


def write_result(suite: str, payload: dict, directory: Path | None = None) -> Path:
    """Write ``payload`` as ``<suite>--<machine slug>.json`` and return the path. ``payload`` is the
    bench's dict; its ``"machine"`` entry (default: :func:`machine_info` now) goes into the
    envelope, everything else under ``"results"``. The file is checked against the schema first."""
    payload = dict(payload)
    machine = payload.pop("machine", None) or machine_info()
    payload.pop("load_average_end", None)  # the envelope records it
    result = json.loads(json.dumps(make_result(suite, payload, machine), default=str))
    errors = validate_result(result)
    if errors:
        raise ValueError(f"result of suite {suite!r} does not follow {SCHEMA_PATH}: " + "; ".join(errors))
    path = result_path(suite, machine, directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    return path


def load_schema() -> dict:
    return json.loads(SCHEMA_PATH.read_text())


_JSON_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def _type_ok(value: object, name: str) -> bool:
    if name == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if name == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, _JSON_TYPES[name])


def schema_errors(value: object, schema: dict, where: str = "$") -> list[str]:
    """Where ``value`` breaks ``schema``: the JSON Schema keywords bench/results/schema.json uses
    (type, const, enum, required, properties, additionalProperties: false, items, minItems,
    minLength, pattern, minimum), each error naming the JSON path at fault. Empty: valid."""
    errors: list[str] = []
    types = schema.get("type")
    if types is not None:
        names = [types] if isinstance(types, str) else list(types)
        if not any(_type_ok(value, n) for n in names):
            return [f"{where}: expected {' or '.join(names)}, got {type(value).__name__} {value!r:.60}"]
    if "const" in schema and value != schema["const"]:
        errors.append(f"{where}: expected {schema['const']!r}, got {value!r:.60}")
    if "enum" in schema and value not in schema["enum"]:
        errors.append(f"{where}: {value!r:.60} is not one of {schema['enum']}")
    if isinstance(value, str):
        if len(value) < schema.get("minLength", 0):
            errors.append(f"{where}: shorter than {schema['minLength']} characters")
        if "pattern" in schema and not re.search(schema["pattern"], value):
            errors.append(f"{where}: {value!r:.60} does not match {schema['pattern']!r}")
    if _type_ok(value, "number") and "minimum" in schema and value < schema["minimum"]:
        errors.append(f"{where}: {value} < minimum {schema['minimum']}")
    if isinstance(value, dict):
        for key in schema.get("required", []):
            if key not in value:
                errors.append(f"{where}: missing key {key!r}")
        properties = schema.get("properties", {})
        for key, item in value.items():
            if key in properties:
                errors += schema_errors(item, properties[key], f"{where}.{key}")
            elif schema.get("additionalProperties") is False:
                errors.append(f"{where}: unexpected key {key!r} (known: {sorted(properties)})")
            elif isinstance(schema.get("additionalProperties"), dict):
                errors += schema_errors(item, schema["additionalProperties"], f"{where}.{key}")
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0):
            errors.append(f"{where}: fewer than {schema['minItems']} items")
        if "items" in schema:
            for i, item in enumerate(value):
                errors += schema_errors(item, schema["items"], f"{where}[{i}]")
    return errors


def validate_result(result: object, path: Path | None = None) -> list[str]:
    """Errors of one result against bench/results/schema.json, plus what the schema cannot say:
    a ``null`` command only in a file converted from the former layout, and (given its ``path``)
    a file name ``<suite>--<machine slug>.json`` matching its content. Empty: valid."""
    errors = schema_errors(result, load_schema())
    if errors or not isinstance(result, dict):
        return errors
    if result["command"] is None and "converted_from" not in result:
        errors.append("$.command: null only in a file converted from the former layout ('converted_from')")
    if path is not None:
        expected = f"{result['suite']}--{machine_slug(result['machine'])}.json"
        if Path(path).name != expected:
            errors.append(f"file name {Path(path).name!r}: its suite and machine give {expected!r}")
    return errors


def read_result(path: Path) -> dict:
    """A result file, checked: ValueError naming the file and every error if it breaks the schema."""
    result = json.loads(Path(path).read_text())
    errors = validate_result(result, path)
    if errors:
        raise ValueError(f"{path}: " + "; ".join(errors))
    return result


def parse_size(text: str) -> tuple[int, int]:
    h, w = text.lower().split("x")
    return int(h), int(w)
