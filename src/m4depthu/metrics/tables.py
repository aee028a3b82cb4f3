"""Tables of metric values (terminal and markdown, laid out like the paper's Table I), shared by
training's test table and eval.py."""

from __future__ import annotations

import math
from collections.abc import Mapping

from rich.console import Console
from rich.table import Table


# The paper's Table I columns, then the other Eigen metrics.
HEADLINE_METRICS = ("AbsRel", "AuSE_AbsRel", "RMSE_log", "AuSE_RMSE_log", "Delta1", "AuSE_Delta")
OTHER_METRICS = ("SqRel", "RMSE", "Delta2", "Delta3")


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
        table.add_column(name.replace("Delta1", "δ<1.25").replace("AuSE_Delta", "AuSE δ"), justify="right")
    for label, metrics in rows.items():
        cells = []
        for name in (*HEADLINE_METRICS, *OTHER_METRICS):
            value = metrics.get(name)
            cells.append("–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.4f}")
        table.add_row(label, *cells)
    return table


def markdown_table(rows: Mapping[str, Mapping[str, float]]) -> str:
    """The same table in markdown, laid out like the paper's Table I."""
    names = ("AbsRel", "AuSE_AbsRel", "RMSE_log", "AuSE_RMSE_log", "Delta1", "AuSE_Delta")
    header = "| Method | AbsRel | AuSE AbsRel | RMSE log | AuSE RMSE log | δ<1.25 | AuSE δ |"
    lines = [header, "|---" * 7 + "|"]
    for label, metrics in with_random_ordering_rows(rows).items():
        cells = [f"{metrics[n]:.3f}" if n in metrics and not math.isnan(metrics[n]) else "–" for n in names]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def print_table(rows: Mapping[str, Mapping[str, float]], title: str) -> None:
    Console(width=200).print(metrics_table(rows, title))

