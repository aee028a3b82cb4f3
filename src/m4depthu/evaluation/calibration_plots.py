"""Calibration pictures: the reliability diagram and the coverage by depth range.

matplotlib's object-oriented API with the Agg canvas only; each PNG is written atomically.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from m4depthu import result_files
from m4depthu.metrics.calibration import NOMINAL_COVERAGES

_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def plot_reliability_diagram(
    curves: Mapping[str, Mapping[str, Sequence[float]]],
    miscalibration: Mapping[str, float],
    path: str | Path,
    title: str,
) -> None:
    """Observed against nominal coverage of the central depth intervals, one line per method,
    with the diagonal (calibrated); the legend gives each method's miscalibration area.

    Args:
        curves: ``{method: {"nominal": [...], "observed": [...]}}`` (CalibrationMetrics.calibration_curve).
        miscalibration: ``{method: MiscalibrationArea}``.
    """
    fig = Figure(figsize=(5.2, 5.0), layout="constrained")
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1], color="grey", linestyle="--", linewidth=1, label="calibrated")
    for k, (label, curve) in enumerate(curves.items()):
        nominal = np.concatenate([[0.0], np.asarray(curve["nominal"], dtype=float), [1.0]])
        observed = np.concatenate([[0.0], np.asarray(curve["observed"], dtype=float), [1.0]])
        ax.plot(
            nominal,
            observed,
            color=_COLOURS[k % len(_COLOURS)],
            label=f"{label} (miscalibration area {miscalibration.get(label, float('nan')):.3f})",
        )
    ax.set(
        xlim=(0, 1),
        ylim=(0, 1),
        xlabel="nominal coverage of the central interval",
        ylabel="observed fraction of pixels inside",
        title="Reliability diagram",
    )
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title, fontsize=9)
    result_files.save_figure(fig, path)


def plot_coverage_by_depth(rows: Mapping[str, Sequence[Mapping[str, float]]], path: str | Path, title: str) -> None:
    """Observed coverage of the nominal intervals per ground-truth depth range, one panel per
    nominal coverage (its value drawn as a line), one bar group per range.

    Args:
        rows: ``{method: CalibrationMetrics.coverage_by_depth()}``.
    """
    methods = list(rows)
    fig = Figure(figsize=(3.2 * len(NOMINAL_COVERAGES), 3.6), layout="constrained")
    axes = fig.subplots(1, len(NOMINAL_COVERAGES), sharey=True)
    for ax, p in zip(np.atleast_1d(axes), NOMINAL_COVERAGES):
        key = f"Coverage{round(p * 100)}"
        ranges = rows[methods[0]]
        x = np.arange(len(ranges))
        width = 0.8 / max(len(methods), 1)
        for k, method in enumerate(methods):
            values = [r[key] for r in rows[method]]
            ax.bar(
                x + (k - (len(methods) - 1) / 2) * width, values, width, color=_COLOURS[k % len(_COLOURS)], label=method
            )
        ax.axhline(p, color="black", linestyle="--", linewidth=1)
        ax.set_xticks(x, [f"{r['depth_min']:g}–{r['depth_max']:g}" for r in ranges], rotation=30, fontsize=7)
        ax.set(ylim=(0, 1), xlabel="ground-truth depth [m]", title=f"nominal {round(p * 100)} %")
        ax.grid(alpha=0.3, axis="y")
    np.atleast_1d(axes)[0].set_ylabel("observed coverage")
    np.atleast_1d(axes)[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(title, fontsize=9)
    result_files.save_figure(fig, path)
