"""The paper's Table II (Robust MVD benchmark, KITTI, 93 key frames) with this run's rows beside it.

:func:`table_ii_markdown` lays out metrics.md's Table II section: the paper's rows (numbers as
published, their timings measured by the paper's authors on their machines) and one row per
evaluated method with the benchmark's AbsRel and AuSE (``RMVD_AbsRel``, ``RMVD_AuSE`` of
:class:`~m4depthu.metrics.robustmvd.RobustMVDMetrics`) and the mean wall time of the network step
per frame that continues a sequence (a sequence's first frame skips the refiner) on this run's device
(named under the table).
"""

from __future__ import annotations

import math
import platform
from collections.abc import Mapping, Sequence
from pathlib import Path

import torch

from m4depthu.result_files import write_text as write_text_atomic

#: (method, causal, AbsRel, AuSE, time [ms]) as published in the paper's Table II.
PAPER_ROWS: tuple[tuple[str, bool, float, float, float], ...] = (
    ("MVSNet", False, 0.140, 0.025, 150),
    ("Fast-MVSNet", False, 0.121, 0.034, 350),
    ("Vis-MVSNet", False, 0.103, 0.028, 820),
    ("Robust MVD", False, 0.071, 0.017, 60),
    ("M4Depth+U_rho", True, 0.086, 0.020, 26),
)
#: This run's metrics shown under Table II: the Eigen ones beside the benchmark's.
SIDE_BY_SIDE: tuple[str, ...] = ("AbsRel", "RMVD_AbsRel", "Delta1", "RMVD_Inliers103", "AuSE_AbsRel", "RMVD_AuSE")
#: Frames left out of the time per frame at the start of a run (warm-up; the benchmark skips 3 samples).
BURN_IN_FRAMES: int = 3


def device_name(device: torch.device | str) -> str:
    """The machine a time was measured on: the GPU's name for CUDA, else the CPU model."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip() + f" ({torch.get_num_threads()} threads)"
    except OSError:
        pass
    return (platform.processor() or platform.machine() or "CPU") + f" ({torch.get_num_threads()} threads)"


def ms_per_frame(step_seconds: Sequence[float], burn_in: int = BURN_IN_FRAMES) -> float:
    """Mean step time in ms over the streamed frames after the first ``burn_in`` (all if fewer); NaN if none."""
    times = list(step_seconds)
    kept = times[burn_in:] if len(times) > burn_in else times
    return 1000.0 * sum(kept) / len(kept) if kept else math.nan


def _cell(value: float | None, digits: int) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def table_ii_markdown(
    rows: Mapping[str, Mapping[str, float]],
    times_ms: Mapping[str, float],
    device: str,
    image_size: Sequence[int],
    frames_per_key: int,
) -> str:
    """Markdown of Table II: the paper's rows, then one row per method of ``rows`` (this run).

    Args:
        rows: ``{method: metrics}`` with ``RMVD_AbsRel`` and ``RMVD_AuSE``.
        times_ms: ``{method: ms per frame}`` on ``device`` (:func:`ms_per_frame`).
        device: where this run's times were measured (:func:`device_name`).
        image_size: (H, W) the network ran at.
        frames_per_key: frames streamed per key frame (context + key).
    """
    lines = [
        "| Method | Causal | AbsRel ↓ | AuSE ↓ | Time [ms] | Source |",
        "|---|---|---|---|---|---|",
    ]
    for name, causal, absrel, ause, ms in PAPER_ROWS:
        lines.append(
            f"| {name} | {'yes' if causal else 'no'} | {absrel:.3f} | {ause:.3f} | {ms:g} | paper"
            f"{' (V100)' if causal else ''} |"
        )
    for label, metrics in rows.items():
        lines.append(
            f"| {label} (this run) | yes | {_cell(metrics.get('RMVD_AbsRel'), 3)} | "
            f"{_cell(metrics.get('RMVD_AuSE'), 3)} | {_cell(times_ms.get(label), 1)} | this run |"
        )
    lines += [
        "",
        "This run, both definitions side by side (Eigen: this project's, valid 1e-3 < gt < 80 m, pooled AuSE; "
        "RMVD: the benchmark's):",
        "",
        "| Method | " + " | ".join(SIDE_BY_SIDE) + " |",
        "|---" * (len(SIDE_BY_SIDE) + 1) + "|",
    ]
    for label, metrics in rows.items():
        lines.append(f"| {label} | " + " | ".join(_cell(metrics.get(k), 3) for k in SIDE_BY_SIDE) + " |")
    images = {label: metrics.get("RMVD_num_images") for label, metrics in rows.items()}
    counts = ", ".join(f"{label}: {_cell(n, 0)}" for label, n in images.items())
    return (
        "\n".join(lines) + "\n\n"
        f"This run: Robust MVD definitions (no alignment, prediction clipped to [0.1, 100] m, gt > 0, per-image "
        f"mean; AuSE per image, normalised, 100 steps) on the key frames' ground truth at its resolution; key "
        f"frames scored: {counts}. Time: mean wall time of the network step per frame that continues a sequence "
        f"({int(frames_per_key)} frames streamed per key frame; the first {BURN_IN_FRAMES} timed frames left out) at "
        f"{int(image_size[0])}x{int(image_size[1])} on **{device}**. The paper's times were measured by its "
        f"authors (M4Depth+U_rho on an NVIDIA V100); the other rows are the benchmark's published numbers.\n"
    )


def append_table_ii(metrics_md: Path, text: str) -> Path:
    """Append the Table II section to metrics.md (rewritten atomically)."""
    before = metrics_md.read_text() if metrics_md.is_file() else ""
    return write_text_atomic(
        metrics_md, before + "\n## Table II — Robust MVD benchmark, KITTI (93 key frames)\n\n" + text
    )
