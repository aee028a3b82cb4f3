"""The multirun summary (training/sweep_summary.py): a row per job from the job's own row file,
rebuilt as each job ends; nothing for a single run. The end-to-end sweep is in test_run_record.py."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from hydra.core.utils import JobReturn, JobStatus
from hydra.types import RunMode
from omegaconf import OmegaConf

from m4depthu.training.sweep_summary import ROW_FILE, SUMMARY_CSV, SUMMARY_MD, SweepSummary
from tests.helpers import compose_config


def job_config(sweep: Path, num: int, beta: float, mode: RunMode = RunMode.MULTIRUN):
    """What Hydra gives ``on_job_end``: the job's config with its ``hydra`` node."""
    run_dir = sweep / f"{num}_loss.beta={beta}"
    run_dir.mkdir(parents=True)
    (run_dir / "test_metrics.json").write_text(json.dumps({"AbsRel": 0.1 * (num + 1), "NLL": 2.0}))
    return OmegaConf.create(
        {
            "callbacks": {"model_checkpoint": {"monitor": "val/AuSE_AbsRel"}},
            "hydra": {
                "mode": mode,
                "sweep": {"dir": str(sweep)},
                "runtime": {"output_dir": str(run_dir)},
                "job": {"num": num, "config": {"override_dirname": {"exclude_keys": ["paths.log_dir"]}}},
            },
        }
    )


def job_return(beta: float, value, status: JobStatus = JobStatus.COMPLETED) -> JobReturn:
    result = JobReturn(overrides=[f"loss.beta={beta}", "logger=csv", "paths.log_dir=/somewhere"], status=status)
    result.return_value = value
    return result


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_each_job_adds_its_row_and_the_table_is_rebuilt_from_the_row_files(tmp_path):
    callback = SweepSummary()
    sweep = tmp_path / "multiruns" / "2026-12-21_10-00-00"
    # Job 1 ends first (a cluster launcher), then job 0; job 2 fails.
    callback.on_job_end(job_config(sweep, 1, 0.05), job_return(0.05, 0.7))
    assert [r["job"] for r in read_csv(sweep / SUMMARY_CSV)] == ["1"]  # written as soon as a job ends
    callback.on_job_end(job_config(sweep, 0, 0.02), job_return(0.02, 0.5))
    callback.on_job_end(job_config(sweep, 2, 0.1), job_return(0.1, RuntimeError("boom"), JobStatus.FAILED))
    assert len(list(sweep.glob(f"*/{ROW_FILE}"))) == 3  # each row in its own job's folder
    rows = read_csv(sweep / SUMMARY_CSV)
    assert [r["job"] for r in rows] == ["0", "1", "2"]
    assert [r["overrides"] for r in rows] == [f"loss.beta={b} logger=csv" for b in (0.02, 0.05, 0.1)]  # paths left out
    assert [r["best_value"] for r in rows] == ["0.5", "0.7", ""] and rows[2]["status"] == "failed"
    assert rows[0]["monitor"] == "val/AuSE_AbsRel" and float(rows[1]["test/AbsRel"]) == 0.2
    assert rows[0]["run_dir"] == "0_loss.beta=0.02" and "test/NLL" in rows[0]
    markdown = (sweep / SUMMARY_MD).read_text()
    assert "Every job: `logger=csv`" in markdown
    assert (
        "| 0 | `loss.beta=0.02` | val/AuSE_AbsRel = 0.5 | 0.1 |" in markdown
        and "| 2 | `loss.beta=0.1` | failed |" in markdown
    )

    # A job's row file left by a concurrent job is picked up by the next rebuild, and at the end.
    row = json.loads((sweep / "0_loss.beta=0.02" / ROW_FILE).read_text())
    (sweep / "3_x").mkdir()
    (sweep / "3_x" / ROW_FILE).write_text(json.dumps({**row, "job": 3, "run_dir": str(sweep / "3_x")}))
    callback.on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(sweep)}}}))
    assert [r["job"] for r in read_csv(sweep / SUMMARY_CSV)] == ["0", "1", "2", "3"]


def test_a_single_run_writes_no_summary(tmp_path):
    SweepSummary().on_job_end(job_config(tmp_path, 0, 0.02, RunMode.RUN), job_return(0.02, 0.5))
    assert not list(tmp_path.rglob("sweep_summary*"))


def test_the_summary_is_a_hydra_callback_of_every_training_run():
    cfg = compose_config("train", return_hydra_config=True)
    assert cfg.hydra.callbacks.sweep_summary._target_ == "m4depthu.training.sweep_summary.SweepSummary"
