"""Evaluation pictures: sparsification(-error) curves (paper Fig. 3) and sample frames.

Only matplotlib's object-oriented API with the Agg canvas is used (no pyplot, no display, no
global backend switch). Every PNG is written through a temporary file and a rename.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib import colormaps
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, NullLocator

from m4depthu import result_files
from m4depthu.uncertainty_mode import UncertaintyMode
from m4depthu.visualization import DEPTH_COLORMAP, ERROR_COLORMAP, UNCERTAINTY_COLORMAP, to_rgb8

#: Display name, y-axis label of the curves, and the AuSE key of each sparsification metric.
CURVE_METRICS: dict[str, tuple[str, str, str]] = {
    "AbsRel": ("AbsRel", "AbsRel of the remaining pixels", "AuSE_AbsRel"),
    "RMSE_log": ("RMSE_log", "RMSE_log of the remaining pixels", "AuSE_RMSE_log"),
    "Delta": ("Delta1 (δ<1.25)", "Delta1 (δ<1.25 accuracy) of the remaining pixels", "AuSE_Delta"),
}
INVALID_COLOUR = "#9a9a9a"  # grey: distinct from both ends of the depth and error colour maps
_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def _np(x: torch.Tensor | np.ndarray) -> np.ndarray:
    if torch.is_tensor(x):
        x = x.detach().double().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def plot_curves(
    curves: Mapping[str, Mapping[str, torch.Tensor | np.ndarray]],
    ause: Mapping[str, float],
    metric: str,
    path: str | Path,
    title: str,
) -> None:
    """Sparsification curves and sparsification-error curves of one metric, one line per method.

    Args:
        curves: ``{method label: {"fraction", "uncertainty", "oracle"}}``, each (981,) — the
            output of :meth:`EvaluationProtocol.sparsification_curves` for ``metric``.
        ause: ``{method label: AuSE value}`` shown in the legend.
        metric: ``"AbsRel"``, ``"RMSE_log"`` or ``"Delta"``.
        path: PNG file to write.
        title: figure title (e.g. the evaluation set).

    Left panel: the metric of the remaining pixels versus the removed fraction, for the
    uncertainty ordering (solid) and the oracle ordering (dashed). Right panel: the
    sparsification error S_unc − S_oracle (paper Fig. 3; negative for δ, an accuracy).
    """
    name, ylabel, _ = CURVE_METRICS[metric]
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    left, right = fig.subplots(1, 2)
    for k, (label, c) in enumerate(curves.items()):
        colour = _COLOURS[k % len(_COLOURS)]
        frac, unc, ora = _np(c["fraction"]), _np(c["uncertainty"]).copy(), _np(c["oracle"]).copy()
        if metric == "RMSE_log":
            # Point 0 of the reference curves is the mean *squared* log error (sqrt only applied
            # to the later points); plot the RMSE there too. Identical in both curves: the error
            # curve and the AuSE are unchanged.
            unc[0], ora[0] = math.sqrt(unc[0]), math.sqrt(ora[0])
        left.plot(frac, unc, color=colour, label=f"{label}: uncertainty")
        left.plot(frac, ora, color=colour, linestyle="--", label=f"{label}: oracle")
        value = ause.get(label, float("nan"))
        right.plot(frac, unc - ora, color=colour, label=f"{label} ({CURVE_METRICS[metric][2]} {value:.4f})")
    left.set(xlabel="fraction of pixels removed", ylabel=ylabel, title=f"Sparsification curves — {name}")
    right.set(xlabel="fraction of pixels removed", ylabel="S_unc − S_oracle", title=f"Sparsification error — {name}")
    right.axhline(0.0, color="grey", linewidth=0.8)
    for ax in (left, right):
        ax.set_xlim(0.0, 1.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    result_files.save_figure(fig, path)


@dataclass
class SampleEstimate:
    """One method's outputs on a sample frame (maps (H, W) on the CPU)."""

    label: str
    depth: np.ndarray  # metres
    uncertainty: np.ndarray  # relative (unitless) or probabilistic sigma_z (metres)
    uncertainty_mode: str


def _robust_range(
    values: np.ndarray, lo_pct: float, hi_pct: float, fallback: tuple[float, float]
) -> tuple[float, float]:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return fallback
    lo, hi = (float(v) for v in np.percentile(finite, [lo_pct, hi_pct]))
    return (lo, hi) if hi > lo else (lo, lo * 1.01 + 1e-6)


def _log_ticks(lo: float, hi: float) -> list[float]:
    """1-2-5 ticks inside [lo, hi] (at least the two ends)."""
    ticks = [m * 10.0**k for k in range(-3, 4) for m in (1, 2, 5) if lo <= m * 10.0**k <= hi]
    return ticks if len(ticks) >= 2 else [lo, hi]


def plot_sample(
    image: np.ndarray | torch.Tensor,
    depth_gt: np.ndarray,
    estimates: Sequence[SampleEstimate],
    path: str | Path,
    title: str,
    min_depth: float = 1e-3,
    max_depth: float = 80.0,
    max_rel_error: float = 0.5,
) -> None:
    """One frame: RGB | gt depth | estimated depth | uncertainty | error, one row per method.

    Args:
        image: (3, H, W) or (H, W, 3) RGB nominally in [0, 1].
        depth_gt: (H, W) metres, 0 = invalid.
        estimates: one entry per method.
        min_depth, max_depth: the protocol's valid gt range and clipping (grey = invalid gt).
        max_rel_error: upper end of the error colour bar (|e − g| / g, the per-pixel AbsRel).

    Depth is shown on a log scale shared by gt and estimates (2–98th percentile of the valid gt),
    near = bright; uncertainty from 0 to its 99th percentile (the colour maps of
    :mod:`m4depthu.visualization`) (unitless Δz for U_rho, σ_z in metres for U_z).
    """
    gt = np.asarray(depth_gt, dtype=np.float64)
    valid = (gt > min_depth) & (gt < max_depth)
    d_lo, d_hi = _robust_range(gt[valid], 2, 98, (1.0, max_depth))
    depth_norm = LogNorm(vmin=max(d_lo, min_depth), vmax=max(d_hi, max(d_lo, min_depth) * 1.01))
    rgb = to_rgb8(image)

    rows = max(len(estimates), 1)
    aspect = gt.shape[0] / max(gt.shape[1], 1)
    panel = 3.6  # inches per panel (image + colour bar)
    fig = Figure(figsize=(5 * panel, rows * (0.75 * panel * aspect + 0.6) + 0.4), layout="constrained")
    axes = np.atleast_2d(fig.subplots(rows, 5))

    def show(ax, data, cmap, norm, label, bar_label=None, extend="neither"):
        mappable = ax.imshow(
            data, cmap=colormaps[cmap].with_extremes(bad=INVALID_COLOUR), norm=norm, interpolation="nearest"
        )
        ax.set_title(label, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        if bar_label is not None:
            bar = fig.colorbar(mappable, ax=ax, shrink=0.85, label=bar_label, extend=extend)
            if isinstance(norm, LogNorm):  # plain metres (5, 10, 20, ...) instead of 10^1
                bar.ax.yaxis.set_minor_locator(NullLocator())
                bar.set_ticks(_log_ticks(float(norm.vmin), float(norm.vmax)))
                bar.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))

    gt_masked = np.ma.masked_where(~valid, gt)
    for r, est in enumerate(estimates):
        axes[r, 0].imshow(rgb)
        axes[r, 0].set_title("RGB", fontsize=9)
        axes[r, 0].set_xticks([])
        axes[r, 0].set_yticks([])
        axes[r, 0].set_ylabel(est.label, fontsize=10)
        show(
            axes[r, 1], gt_masked, DEPTH_COLORMAP, depth_norm, "ground-truth depth (grey: invalid)", "depth [m]", "both"
        )
        e = np.clip(np.asarray(est.depth, dtype=np.float64), min_depth, max_depth)
        show(axes[r, 2], e, DEPTH_COLORMAP, depth_norm, f"{est.label}: depth", "depth [m]", "both")
        u = np.asarray(est.uncertainty, dtype=np.float64)
        _, u_hi = _robust_range(u, 0, 99, (0.0, 1.0))
        unit = UncertaintyMode.parse(est.uncertainty_mode).unit
        show(
            axes[r, 3],
            u,
            UNCERTAINTY_COLORMAP,
            Normalize(0.0, max(u_hi, 1e-12)),
            f"{est.label}: uncertainty",
            unit,
            "max",
        )
        g = np.clip(gt, min_depth, max_depth)
        err = np.ma.masked_where(~valid, np.abs(e - g) / g)
        show(
            axes[r, 4],
            err,
            ERROR_COLORMAP,
            Normalize(0.0, max_rel_error),
            f"{est.label}: |ẑ − z| / z",
            "relative error",
            "max",
        )
    fig.suptitle(title, fontsize=10)
    result_files.save_figure(fig, path)
