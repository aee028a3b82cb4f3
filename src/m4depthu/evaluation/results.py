"""eval.py's result files, one writer per file (each written atomically): metrics.json,
metrics.md, per_trajectory.csv, per_frame.csv, sparsification_curves.csv, the sparsification plots,
the calibration plots and the sample pictures (docs/evaluation.md lists them)."""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from m4depthu.evaluation.calibration_plots import plot_coverage_by_depth, plot_reliability_diagram
from m4depthu.evaluation.models import CapturedSample, EvaluatedModel, _training_split
from m4depthu.evaluation.plots import CURVE_METRICS, plot_curves, plot_sample
from m4depthu.inference.precision import int8_scheme_name
from m4depthu.metrics.depth import EIGEN_METRIC_NAMES
from m4depthu.metrics.tables import calibration_markdown_table, markdown_table, plain_metrics
from m4depthu.result_files import write_json
from m4depthu.result_files import write_text as write_text_atomic


def _csv_text(rows: list[dict[str, Any]], columns: list[str]) -> str:
    buffer = io.StringIO()
    pd.DataFrame(rows, columns=columns).to_csv(buffer, index=False, float_format="%.8g")
    return buffer.getvalue()


def per_trajectory_rows(models: list[EvaluatedModel]) -> list[dict[str, Any]]:
    """One row per (method, trajectory CSV) with its Eigen metrics and ``num_images``."""
    rows = []
    for model in models:
        for key, metrics in model.protocol.compute_per_trajectory().items():
            rows.append({"method": model.label, "trajectory": key, **plain_metrics(metrics)})
    return rows


def write_metrics_json(
    output_dir: Path, models: list[EvaluatedModel], results: Mapping[str, Mapping[str, float]], meta: dict[str, Any]
) -> Path:
    """metrics.json: the run's facts (``meta``) and, per method, checkpoint, mode, precision,
    training split and metrics."""
    summary = dict(meta)
    summary["methods"] = {}
    for m in models:
        calibration = m.net.uncertainty_calibration
        summary["methods"][m.label] = {
            "checkpoint": str(m.ckpt_path),
            "uncertainty_mode": m.net.uncertainty_mode,
            "precision": m.precision,
            "int8_scheme": int8_scheme_name(m.net),
            "trained_on": _training_split(m.run_config),
            "uncertainty_calibration": calibration.to_dict() if calibration is not None else None,
            "metrics": dict(results[m.label]),
            "calibration_curve": m.protocol.calibration_curve(),
            "coverage_by_depth": m.protocol.coverage_by_depth(),
        }
    return write_json(output_dir / "metrics.json", summary)


def write_metrics_md(output_dir: Path, results: Mapping[str, Mapping[str, float]], title: str) -> Path:
    """metrics.md: the Table-I layout, then the uncertainty calibration (docs/metrics.md)."""
    text = f"## {title}\n\n" + markdown_table(results)
    calibration = calibration_markdown_table(results)
    if calibration:
        text += "\n### Uncertainty calibration (central intervals of the loss's error model)\n\n" + calibration
    return write_text_atomic(output_dir / "metrics.md", text)


def write_calibration_plots(
    output_dir: Path, models: list[EvaluatedModel], results: Mapping[str, Mapping[str, float]], title: str
) -> list[Path]:
    """reliability_diagram.png and coverage_by_depth.png of the models with calibration metrics."""
    with_pixels = [
        m for m in models if m.protocol.calibration is not None and results[m.label].get("CalibrationNumPixels", 0) > 0
    ]
    if not with_pixels:
        return []
    curves = {m.label: m.protocol.calibration_curve() for m in with_pixels}
    areas = {m.label: results[m.label]["MiscalibrationArea"] for m in with_pixels}
    reliability = output_dir / "reliability_diagram.png"
    plot_reliability_diagram(curves, areas, reliability, title)
    by_depth = output_dir / "coverage_by_depth.png"
    plot_coverage_by_depth({m.label: m.protocol.coverage_by_depth() for m in with_pixels}, by_depth, title)
    return [reliability, by_depth]


def write_per_trajectory_csv(output_dir: Path, models: list[EvaluatedModel]) -> Path:
    """Write ``per_trajectory.csv`` (one row per method and trajectory: :func:`per_trajectory_rows`); returns it."""
    columns = ["method", "trajectory", *EIGEN_METRIC_NAMES, "num_images"]
    return write_text_atomic(output_dir / "per_trajectory.csv", _csv_text(per_trajectory_rows(models), columns))


def write_per_frame_csv(output_dir: Path, models: list[EvaluatedModel]) -> Path:
    """Write ``per_frame.csv`` (one row per method and evaluated frame: Eigen metrics and AuSE); returns its path."""
    rows = [{"method": m.label, **r} for m in models for r in m.frame_rows]
    columns = ["method", "frame", "sample_id", "trajectory", *EIGEN_METRIC_NAMES, "ause"]
    return write_text_atomic(output_dir / "per_frame.csv", _csv_text(rows, columns))


def sparsification_curves(models: list[EvaluatedModel]) -> dict[str, dict[str, dict]]:
    """``{method: {metric: {"fraction", "uncertainty", "oracle"}}}`` of every model's protocol."""
    return {m.label: m.protocol.sparsification_curves() for m in models}


def write_sparsification_csv(output_dir: Path, curves: Mapping[str, Mapping[str, Mapping]]) -> Path:
    """Write ``sparsification_curves.csv`` from :func:`sparsification_curves` (one row per method, metric and
    fraction removed, with ``error`` = uncertainty - oracle); returns its path."""
    rows = []
    for label, per_metric in curves.items():
        for metric, c in per_metric.items():
            frac, unc, ora = (c[k].double().cpu().numpy() for k in ("fraction", "uncertainty", "oracle"))
            rows += [
                {"method": label, "metric": metric, "fraction": f, "uncertainty": u, "oracle": o, "error": u - o}
                for f, u, o in zip(frac, unc, ora)
            ]
    columns = ["method", "metric", "fraction", "uncertainty", "oracle", "error"]
    return write_text_atomic(output_dir / "sparsification_curves.csv", _csv_text(rows, columns))


def write_sparsification_plots(
    output_dir: Path,
    curves: Mapping[str, Mapping[str, Mapping]],
    results: Mapping[str, Mapping[str, float]],
    title: str,
) -> list[Path]:
    """sparsification_<metric>.png for each metric with an AuSE (>= 999 pixels)."""
    written = []
    for metric, (_, _, ause_key) in CURVE_METRICS.items():
        usable = {
            label: c[metric] for label, c in curves.items() if not math.isnan(results[label].get(ause_key, math.nan))
        }
        if not usable:
            print(f"note: no sparsification plot for {metric} (fewer than 999 AuSE pixels)")
            continue
        path = output_dir / f"sparsification_{metric}.png"
        plot_curves(usable, {label: results[label][ause_key] for label in usable}, metric, path, title)
        written.append(path)
    return written


def write_samples(output_dir: Path, samples: list[CapturedSample], title: str) -> list[Path]:
    """samples/sample_<k>_frame<index>.png: image, ground truth and every method's maps."""
    written = []
    for k, sample in enumerate(samples):
        path = output_dir / "samples" / f"sample_{k:02d}_frame{sample.frame_index:06d}.png"
        plot_sample(
            sample.image,
            sample.depth_gt,
            sample.estimates,
            path,
            f"{title} — frame {sample.frame_index}: {sample.sample_id}",
        )
        written.append(path)
    return written


def write_results(
    output_dir: Path,
    models: list[EvaluatedModel],
    results: Mapping[str, Mapping[str, float]],
    meta: dict[str, Any],
    samples: list[CapturedSample],
    per_frame: bool,
    plots: bool,
    title: str,
) -> list[Path]:
    """Write every result file (each atomically); returns the paths written."""
    written = [
        write_metrics_json(output_dir, models, results, meta),
        write_metrics_md(output_dir, results, title),
        write_per_trajectory_csv(output_dir, models),
    ]
    if per_frame:
        written.append(write_per_frame_csv(output_dir, models))
    curves = sparsification_curves(models)
    written.append(write_sparsification_csv(output_dir, curves))
    if plots:
        written += write_sparsification_plots(output_dir, curves, results, title)
        written += write_calibration_plots(output_dir, models, results, title)
        written += write_samples(output_dir, samples, title)
    return written
