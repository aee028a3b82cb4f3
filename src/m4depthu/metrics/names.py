"""The one naming of the metrics: the keys of ``compute()`` are the names everywhere.

Table columns (terminal and metrics.md), metrics.json, logger keys (``<stage>/<key>``), the CSV
files and the checkpoint monitor all use these keys verbatim; the symbols of the paper (δ<1.25,
"AuSE δ") appear only in the legend below a table, in plot titles and in the docs, each next to
its key. ``DESCRIPTIONS`` is that legend.
"""

from __future__ import annotations

from collections.abc import Iterable

#: The paper's Table I columns, in its order.
TABLE_I: tuple[str, ...] = ("AbsRel", "AuSE_AbsRel", "RMSE_log", "AuSE_RMSE_log", "Delta1", "AuSE_Delta")
#: The other Eigen metrics, shown after Table I's columns in the terminal.
OTHER_DEPTH: tuple[str, ...] = ("SqRel", "RMSE", "Delta2", "Delta3")
#: The calibration table's columns (m4depthu.metrics.calibration).
CALIBRATION: tuple[str, ...] = (
    "NLL",
    "Coverage50",
    "Coverage68",
    "Coverage90",
    "Coverage95",
    "MiscalibrationArea",
    "Width68",
    "Width90",
    "Unbounded90",
)

DESCRIPTIONS: dict[str, str] = {
    "AbsRel": "mean |ẑ − z| / z (per image, then averaged)",
    "SqRel": "mean (ẑ − z)² / z",
    "RMSE": "root mean squared error [m]",
    "RMSE_log": "root mean squared log error (gt > 1 m: the reference's mask)",
    "Delta1": "δ<1.25: fraction of pixels with max(ẑ/z, z/ẑ) < 1.25",
    "Delta2": "δ<1.25²",
    "Delta3": "δ<1.25³",
    "AuSE_AbsRel": "area under the sparsification error of AbsRel (pixel-pooled, the paper's)",
    "AuSE_RMSE_log": "area under the sparsification error of RMSE_log",
    "AuSE_Delta": "area under the sparsification error of δ<1.25 (Delta1)",
    "RandomAuSE_AbsRel": "AuSE_AbsRel of the same predictions ordered by a random uncertainty",
    "RandomAuSE_RMSE_log": "AuSE_RMSE_log of a random ordering",
    "RandomAuSE_Delta": "AuSE_Delta of a random ordering",
    "NLL": "mean negative log-likelihood of the gt depth under the loss's error model [nats]",
    "Coverage50": "fraction of gt depths inside the central 50 % interval",
    "Coverage68": "same, 68 % interval",
    "Coverage90": "same, 90 % interval",
    "Coverage95": "same, 95 % interval",
    "MiscalibrationArea": "mean |observed − nominal coverage| over levels 0.01…0.99",
    "Width68": "mean width of the 68 % interval [m], clipped to [0.001, 80]",
    "Width90": "mean width of the 90 % interval [m], clipped to [0.001, 80]",
    "Unbounded90": "fraction of pixels whose 90 % interval is unbounded above",
}


def legend(keys: Iterable[str]) -> str:
    """A markdown legend line for ``keys`` ("`Delta1`: δ<1.25 …; …"), unknown keys skipped."""
    parts = [f"`{k}`: {DESCRIPTIONS[k]}" for k in keys if k in DESCRIPTIONS]
    return "; ".join(parts) + "." if parts else ""
