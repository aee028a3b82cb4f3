"""A multirun's table: ``sweep_summary.csv`` and ``sweep_summary.md`` in its sweep folder, one row
per job (its overrides, best monitored validation value, test metrics and run folder).

:class:`SweepSummary` is a Hydra callback (conf/hydra/default.yaml, ``hydra.callbacks``). As each
job ends it writes the job's row into the job's own folder (``sweep_summary_row.json``), then
rebuilds both tables from every row file under the sweep folder. The jobs of a launcher that runs
them at once (SLURM through submitit: ``on_job_end`` runs in each job's process) thus never
overwrite each other's rows, and a sweep that stops keeps the rows of the jobs that ended; the
tables are rebuilt once more when the multirun ends. A single run writes nothing.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from m4depthu.metrics import names
from m4depthu.result_files import write_json, write_text

log = logging.getLogger(__name__)

ROW_FILE = "sweep_summary_row.json"
SUMMARY_CSV = "sweep_summary.csv"
SUMMARY_MD = "sweep_summary.md"
#: What training/run.py writes into a run folder after the test.
TEST_METRICS_FILE = "test_metrics.json"
#: Test metrics in the markdown table (the paper's Table I); the CSV has every test metric.
MARKDOWN_TEST_METRICS = names.TABLE_I
METRIC_ORDER = (*names.TABLE_I, *names.OTHER_DEPTH, *names.CALIBRATION)


def override_key(override: str) -> str:
    """``"++trainer.max_steps=3"`` -> ``"trainer.max_steps"``."""
    return override.split("=", 1)[0].lstrip("+~")


def shown_overrides(overrides: Sequence[str], exclude_keys: Sequence[str] = ()) -> list[str]:
    """A job's overrides as typed, without the keys that name no setting of the experiment
    (paths, devices: ``hydra.job.config.override_dirname.exclude_keys``)."""
    excluded = set(exclude_keys)
    return [o for o in overrides if override_key(o) not in excluded]


def common_overrides(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The overrides every row shares (in the first row's order)."""
    if not rows:
        return []
    shared = set.intersection(*(set(row.get("overrides") or []) for row in rows))
    return [o for o in rows[0].get("overrides") or [] if o in shared]


def read_test_metrics(run_dir: Path) -> dict[str, float]:
    """The run's ``test_metrics.json`` (empty if the run wrote none, e.g. ``test=false``)."""
    try:
        data = json.loads((run_dir / TEST_METRICS_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return {str(k): float(v) for k, v in data.items() if isinstance(v, (int, float))}


def job_row(config: DictConfig, job_return: JobReturn) -> dict[str, Any]:
    """The row of the job that just ended (``config``: the job's config with its ``hydra`` node)."""
    hydra_cfg = config.hydra
    run_dir = Path(str(hydra_cfg.runtime.output_dir))
    completed = job_return.status == JobStatus.COMPLETED
    value = job_return.return_value if completed else None  # on a failure, .return_value re-raises it
    best = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
    exclude = OmegaConf.select(hydra_cfg, "job.config.override_dirname.exclude_keys", default=[]) or []
    return {
        "job": int(hydra_cfg.job.num),
        "status": "completed" if completed else "failed",
        "overrides": shown_overrides(list(job_return.overrides or []), list(exclude)),
        "monitor": OmegaConf.select(config, "callbacks.model_checkpoint.monitor", default=None),
        "best_value": best,
        "test": read_test_metrics(run_dir),
        "run_dir": str(run_dir.resolve()),
    }


def read_rows(sweep_dir: Path) -> tuple[list[Path], list[dict[str, Any]]]:
    """Every job row under ``sweep_dir``, ordered by job number (unreadable files skipped)."""
    files = sorted(sweep_dir.glob(f"**/{ROW_FILE}"))
    rows = []
    for path in files:
        try:
            rows.append(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, ValueError) as error:
            log.warning("sweep summary: skipping %s (%s)", path, error)
    rows.sort(key=lambda row: (row.get("job", -1), row.get("run_dir", "")))
    return files, rows


def metric_columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The test metrics of any row: Table I, the other depth and calibration metrics, the rest."""
    present = {name for row in rows for name in (row.get("test") or {})}
    known = [name for name in METRIC_ORDER if name in present]
    return known + sorted(present - set(known))


def _relative(path: str, sweep_dir: Path) -> str:
    try:
        return os.path.relpath(path, sweep_dir.resolve())
    except ValueError:  # another drive (Windows)
        return path


def summary_csv(rows: Sequence[Mapping[str, Any]], sweep_dir: Path) -> str:
    """One line per job: job, status, overrides (all of the job's, space-separated), monitor,
    best_value, test/<metric>..., run_dir (relative to the sweep folder)."""
    metrics = metric_columns(rows)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["job", "status", "overrides", "monitor", "best_value", *[f"test/{m}" for m in metrics], "run_dir"])
    for row in rows:
        test = row.get("test") or {}
        writer.writerow(
            [
                row.get("job"),
                row.get("status"),
                " ".join(row.get("overrides") or []),
                row.get("monitor") or "",
                "" if row.get("best_value") is None else row["best_value"],
                *["" if test.get(m) is None else test[m] for m in metrics],
                _relative(row.get("run_dir", ""), sweep_dir),
            ]
        )
    return buffer.getvalue()


def _md_number(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.4g}"


def _md_text(value: Any) -> str:
    return str(value or "").replace("|", "\\|")


def summary_markdown(rows: Sequence[Mapping[str, Any]], sweep_dir: Path) -> str:
    """The same rows as a markdown table with the paper's Table I test metrics; the overrides that
    all jobs share are listed once above it, each row shows its own."""
    metrics = [m for m in MARKDOWN_TEST_METRICS if m in metric_columns(rows)]
    common = common_overrides(rows) if len(rows) > 1 else []
    header = ["job", "overrides", "best validation", *[f"test/{m}" for m in metrics], "run folder"]
    lines = [f"# Sweep {sweep_dir.name}", ""]
    if common:
        lines += [f"Every job: `{_md_text(' '.join(common))}`", ""]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        own = " ".join(o for o in row.get("overrides") or [] if o not in common)
        test = row.get("test") or {}
        best = f"{row['monitor']} = {_md_number(row.get('best_value'))}" if row.get("monitor") else "–"
        if row.get("status") != "completed":
            best = f"{row.get('status')}"
        cells = [
            str(row.get("job")),
            f"`{_md_text(own)}`" if own else "–",
            _md_text(best),
            *[_md_number(test.get(m)) for m in metrics],
            f"`{_md_text(_relative(row.get('run_dir', ''), sweep_dir))}`",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    legend = names.legend(metrics)
    lines += ["", "Every test metric of each job is in sweep_summary.csv." + (f" {legend}" if legend else "")]
    return "\n".join(lines) + "\n"


def write_summary(sweep_dir: str | Path) -> int:
    """Rebuild both tables from the row files under ``sweep_dir`` (atomically; again while other
    jobs' rows keep appearing). Returns the number of rows written."""
    sweep_dir = Path(sweep_dir)
    seen: list[Path] | None = None
    rows: list[dict[str, Any]] = []
    for _ in range(5):
        files, rows = read_rows(sweep_dir)
        if files == seen:
            break
        if rows:
            write_text(sweep_dir / SUMMARY_CSV, summary_csv(rows, sweep_dir))
            write_text(sweep_dir / SUMMARY_MD, summary_markdown(rows, sweep_dir))
        seen = files
    return len(rows)


class SweepSummary(Callback):
    """Hydra callback: a multirun's ``sweep_summary.csv``/``.md`` (see the module docstring)."""

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        if config.hydra.mode != RunMode.MULTIRUN:
            return
        try:
            row = job_row(config, job_return)
            write_json(Path(row["run_dir"]) / ROW_FILE, row)
            write_summary(config.hydra.sweep.dir)
        except OSError as error:  # the table must not end a sweep whose runs go on
            log.warning("sweep summary not written: %s", error)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        if sweep_dir.is_dir():
            try:
                write_summary(sweep_dir)
            except OSError as error:
                log.warning("sweep summary not written: %s", error)
