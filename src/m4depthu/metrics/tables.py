"""Tables of metric values (terminal and markdown, laid out like the paper's Table I), shared by
training's test table and eval.py."""

from __future__ import annotations

import math
from collections.abc import Mapping

from rich.console import Console
from rich.table import Table

from m4depthu.metrics import names

# Column headers are the metric keys themselves (m4depthu.metrics.names): the same names as in
# metrics.json, the logger and the CSV files; metrics.md explains them in a legend.
HEADLINE_METRICS = names.TABLE_I
OTHER_METRICS = names.OTHER_DEPTH
CALIBRATION_COLUMNS = names.CALIBRATION


def plain_metrics(metrics: Mapping[str, object], prefix: str = "") -> dict[str, float]:
    """{name without ``prefix``: float} for scalar entries."""
    out = {}
    for key, value in metrics.items():
        if prefix and not key.startswith(prefix):
            continue
        try:
            out[key[len(prefix) :]] = float(value)  # tensors, numpy scalars, floats
        except (TypeError, ValueError):
            continue
    return out


def with_random_ordering_rows(rows: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """Insert, after each row that has ``RandomAuSE_*`` values, a row with those values as its AuSE
    (the same predictions ordered by a random uncertainty: what an uninformative uncertainty gets)."""
    out: dict[str, dict[str, float]] = {}
    for label, metrics in rows.items():
        out[label] = dict(metrics)
        random = {k.replace("RandomAuSE_", "AuSE_"): v for k, v in metrics.items() if k.startswith("RandomAuSE_")}
        if random:
            out[f"{label}: random uncertainty"] = random
    return out


def metrics_table(rows: Mapping[str, Mapping[str, float]], title: str) -> Table:
    """A rich table with one row per entry of ``rows`` (e.g. {"M4Depth+U_rho": metrics})."""
    rows = with_random_ordering_rows(rows)
    table = Table(title=title)
    table.add_column("")
    for name in (*HEADLINE_METRICS, *OTHER_METRICS):
        table.add_column(name, justify="right")
    for label, metrics in rows.items():
        cells = []
        for name in (*HEADLINE_METRICS, *OTHER_METRICS):
            value = metrics.get(name)
            cells.append("–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.4f}")
        table.add_row(label, *cells)
    return table


def markdown_table(rows: Mapping[str, Mapping[str, float]]) -> str:
    """The same table in markdown, laid out like the paper's Table I, with a legend of the keys."""
    lines = ["| Method | " + " | ".join(HEADLINE_METRICS) + " |", "|---" * (len(HEADLINE_METRICS) + 1) + "|"]
    for label, metrics in with_random_ordering_rows(rows).items():
        cells = [f"{metrics[n]:.3f}" if n in metrics and not math.isnan(metrics[n]) else "–" for n in HEADLINE_METRICS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\n" + names.legend(HEADLINE_METRICS) + "\n"


def _has_calibration(rows: Mapping[str, Mapping[str, float]]) -> bool:
    return any("MiscalibrationArea" in m for m in rows.values())


def _cell(metrics: Mapping[str, float], name: str, digits: int) -> str:
    value = metrics.get(name)
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def calibration_table(rows: Mapping[str, Mapping[str, float]], title: str) -> Table:
    """A rich table of the calibration metrics, one row per method that has them."""
    table = Table(title=title)
    table.add_column("")
    for column in CALIBRATION_COLUMNS:
        table.add_column(column, justify="right")
    for label, metrics in rows.items():
        if "MiscalibrationArea" in metrics:
            table.add_row(label, *(_cell(metrics, name, 3) for name in CALIBRATION_COLUMNS))
    return table


def calibration_markdown_table(rows: Mapping[str, Mapping[str, float]]) -> str:
    """The calibration metrics in markdown (empty string when no row has them)."""
    if not _has_calibration(rows):
        return ""
    lines = ["| Method | " + " | ".join(CALIBRATION_COLUMNS) + " |", "|---" * (len(CALIBRATION_COLUMNS) + 1) + "|"]
    for label, metrics in rows.items():
        if "MiscalibrationArea" in metrics:
            lines.append(f"| {label} | " + " | ".join(_cell(metrics, name, 3) for name in CALIBRATION_COLUMNS) + " |")
    return "\n".join(lines) + "\n\n" + names.legend(CALIBRATION_COLUMNS) + "\n"


def print_table(rows: Mapping[str, Mapping[str, float]], title: str) -> None:
    """Table I (and the calibration metrics of the rows that have them)."""
    console = Console(width=200)
    console.print(metrics_table(rows, title))
    if _has_calibration(rows):
        console.print(calibration_table(rows, f"{title}: uncertainty calibration"))
