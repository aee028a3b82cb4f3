"""Every run records what ran: the flattened resolved config and the run's facts reach wandb's
config, TensorBoard's hparams (with the final test metrics as hparam metrics), the CSV logger's
hparams.yaml, ``run_record.json`` and the checkpoints; a multirun writes its summary table."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from m4depthu.loggers import HPARAM_TEST_METRICS
from m4depthu.training.run_record import build_run_record, count_parameters, flatten_config, git_state
from tests.helpers import REPO, TINY, tiny_net

SMALL_NET = ("model.net.levels=4", "+model.net.encoder_channels=[8,8,8,16]")
BETAS = (0.02, 0.05)


def test_flatten_config_gives_dotted_keys_with_lists_as_json_text():
    flat = flatten_config(
        {
            "loss": {"beta": 0.02, "mode": "relative"},
            "data": {"image_size": [64, 64], "seed": None},
            "logger": {},
            "tags": ["dev", "beta"],
            "test": True,
        }
    )
    assert flat == {
        "loss.beta": 0.02,
        "loss.mode": "relative",
        "data.image_size": "[64, 64]",
        "data.seed": None,
        "logger": "{}",
        "tags": '["dev", "beta"]',
        "test": True,
    }


def test_git_state_is_the_checkout_of_the_package_and_none_for_a_copy_outside_git(tmp_path):
    commit, dirty = git_state(REPO / "src" / "m4depthu")
    if (REPO / ".git").exists():
        head = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
        assert commit == head and isinstance(dirty, bool)
    package = tmp_path / "site-packages" / "m4depthu"  # as a wheel installs it
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    assert git_state(package) == (None, None)
    # A wheel installed inside some other repository (an untracked venv): not that repository's commit.
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    assert git_state(package) == (None, None)


def test_run_record_holds_the_config_and_the_run_facts_as_plain_values():
    import lightning

    net = tiny_net()
    record = build_run_record({"loss": {"beta": 0.05}, "data": {"image_size": [64, 64]}}, net, world_size=2)
    assert record["loss.beta"] == 0.05 and record["data.image_size"] == "[64, 64]"
    assert record["run.num_parameters"] == count_parameters(net) == sum(p.numel() for p in net.parameters()) > 0
    assert record["run.torch_version"] == torch.__version__ and type(record["run.torch_version"]) is str
    assert record["run.lightning_version"] == lightning.__version__ and record["run.world_size"] == 2
    assert record["run.python_version"].count(".") == 2 and record["run.cpu"]
    assert record["run.gpu_count"] == (torch.cuda.device_count() if torch.cuda.is_available() else 0)
    assert {"run.git_commit", "run.git_dirty", "run.m4depthu_version", "run.gpus"} <= set(record)
    assert all(v is None or type(v) in (str, int, float, bool) for v in record.values())


def wandb_offline_config(run_folder: Path) -> dict:
    """The config of an offline wandb run, read from its ``run-<id>.wandb`` transaction log (an
    offline run writes no config.yaml): leveldb-log records (32 KiB blocks, 7-byte headers) after
    wandb's 7-byte file header, each a ``Record`` protobuf; later config updates win."""
    from wandb.proto import wandb_internal_pb2

    (path,) = run_folder.glob("run-*.wandb")
    raw = path.read_bytes()
    assert raw[:4] == b":W&B"
    block, pos, pending, config = 32768, 7, [], {}
    while pos + 7 <= len(raw):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        _, length, kind = struct.unpack("<IHB", raw[pos : pos + 7])
        if kind == 0:
            pos += block - pos % block
            continue
        pending.append(raw[pos + 7 : pos + 7 + length])
        pos += 7 + length
        if kind in (1, 4):  # FULL or LAST: a whole record
            record = wandb_internal_pb2.Record.FromString(b"".join(pending))
            pending = []
            updates = {"config": lambda r: r.config.update, "run": lambda r: r.run.config.update}.get(
                record.WhichOneof("record_type")
            )
            if updates:
                config.update({item.key: json.loads(item.value_json) for item in updates(record)})
    return config


def tensorboard_hparams(folder: Path) -> tuple[list[str], dict, dict[str, float]]:
    """(hparam metric tags, hparams, last value of each scalar) of a TensorBoard run folder."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    events = EventAccumulator(str(folder))
    events.Reload()
    content = events.PluginTagToContent("hparams")
    experiment = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment
    start = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/session_start_info"]).session_start_info
    hparams = {k: v.number_value if v.HasField("number_value") else v.string_value for k, v in start.hparams.items()}
    scalars = {tag: events.Scalars(tag)[-1].value for tag in events.Tags()["scalars"]}
    return [info.name.tag for info in experiment.metric_infos], hparams, scalars


@pytest.mark.slow
def test_a_two_job_beta_sweep_records_each_job_in_every_logger_its_checkpoint_and_the_sweep_summary(tmp_path):
    overrides = [o for o in TINY if not o.startswith(("~", "logger="))] + ["~callbacks.progress_bar"]
    command = [
        sys.executable,
        "train.py",
        "-m",
        f"loss.beta={BETAS[0]},{BETAS[1]}",
        "logger=[csv,tensorboard,wandb]",
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "trainer.limit_val_batches=6",
        "trainer.limit_test_batches=6",
        "test_baselines=false",
        f"paths.log_dir={tmp_path}",
        f"paths.cache_dir={REPO / 'data_cache'}",
        *overrides,
        *SMALL_NET,
    ]
    env = {k: v for k, v in os.environ.items() if not k.startswith("WANDB_")}
    env.update(WANDB_MODE="offline", WANDB_SILENT="true")
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    (sweep,) = (tmp_path / "train" / "multiruns").iterdir()
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and p.name[0].isdigit())
    assert len(jobs) == 2

    for job, beta in zip(jobs, BETAS):
        test_metrics = json.loads((job / "test_metrics.json").read_text())
        # The CSV logger's hparams.yaml and run_record.json: the flattened config and the facts.
        (hparams_file,) = job.glob("csv/*/hparams.yaml")
        hparams = yaml.safe_load(hparams_file.read_text())
        record = json.loads((job / "run_record.json").read_text())
        assert hparams["loss.beta"] == record["loss.beta"] == beta
        assert hparams["data.image_size"] == "[64, 64]" and hparams["model.net.levels"] == 4
        assert hparams["run.num_parameters"] == record["run.num_parameters"] > 0
        commit = hparams["run.git_commit"]
        assert commit is None or re.fullmatch(r"[0-9a-f]{40}", commit)
        assert hparams["run.torch_version"] == torch.__version__
        # wandb (offline): one run per job, its config the job's.
        (run_folder,) = job.glob("wandb/offline-run-*")
        config = wandb_offline_config(run_folder)
        assert config["loss.beta"] == beta and config["run.num_parameters"] == record["run.num_parameters"]
        # TensorBoard: the hparams session with the final test metrics as its metrics.
        (tb_run,) = job.glob("tensorboard/version_*")
        metric_tags, tb_hparams, scalars = tensorboard_hparams(tb_run)
        assert tb_hparams["loss.beta"] == pytest.approx(beta)
        assert {f"hp/test/{m}" for m in HPARAM_TEST_METRICS} <= set(metric_tags)
        assert "hp/best_val/AbsRel_plus_AuSE" in metric_tags
        for name in ("AbsRel", "RMSE_log", "Delta1", "NLL"):
            assert scalars[f"hp/test/{name}"] == pytest.approx(test_metrics[name], rel=1e-6), name
        # The checkpoint keeps the record as plain data.
        checkpoint = torch.load(job / "checkpoints" / "last.ckpt", weights_only=True)
        assert checkpoint["m4depthu"]["run_record"] == record

    # The sweep's table: one row per job, in job order, with what each job ran and measured.
    with open(sweep / "sweep_summary.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [row["job"] for row in rows] == ["0", "1"]
    for row, job, beta in zip(rows, jobs, BETAS):
        test_metrics = json.loads((job / "test_metrics.json").read_text())
        assert f"loss.beta={beta}" in row["overrides"].split() and "paths.log_dir" not in row["overrides"]
        assert row["status"] == "completed" and row["monitor"] == "val/AbsRel_plus_AuSE"
        state = torch.load(job / "checkpoints" / "last.ckpt", weights_only=True)["callbacks"]
        best = next(v for k, v in state.items() if k.startswith("ModelCheckpoint"))["best_model_score"]
        if math.isfinite(float(best)):
            assert float(row["best_value"]) == pytest.approx(float(best))
        else:  # JSON has no inf: the job's row holds null, the table an empty cell
            assert row["best_value"] == ""
        assert float(row["test/AbsRel"]) == pytest.approx(test_metrics["AbsRel"]) and math.isfinite(
            float(row["test/AbsRel"])
        )
        assert row["run_dir"] == job.name
    markdown = (sweep / "sweep_summary.md").read_text()
    table = [line for line in markdown.splitlines() if line.startswith("| ") and not line.startswith("| job")]
    assert len(table) == 2 and f"`loss.beta={BETAS[0]}`" in table[0] and f"`loss.beta={BETAS[1]}`" in table[1]
    assert "test/AbsRel" in markdown and "Every job: `" in markdown
