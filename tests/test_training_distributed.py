"""DDP on 2 CPU processes and Hydra multirun sweeps, with the real configs."""

from __future__ import annotations

import subprocess
import sys

import hydra
import lightning as L
import pandas as pd
import pytest
from omegaconf import OmegaConf

from m4depthu.model.checkpoint import load_network
from m4depthu.training.run import build_module, train
from tests.helpers import REPO, TINY, compose_train


@pytest.mark.slow
def test_ddp_two_cpu_processes_train_and_reduce_validation_metrics(tmp_path):
    cfg = compose_train(
        tmp_path,
        "trainer=ddp_cpu",
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "test=false",
        "callbacks.model_checkpoint.monitor=null",
        "callbacks.model_checkpoint.save_top_k=1",
    )
    train(cfg)
    metrics = pd.read_csv(next((tmp_path / "csv").glob("**/metrics.csv")))
    ddp_val = metrics.dropna(subset=["val/AbsRel"]).iloc[-1]
    assert int(ddp_val["step"]) in (1, 2)
    last = tmp_path / "checkpoints" / "last.ckpt"
    assert last.is_file()

    # The same weights validated in one process give the same, rank-reduced numbers.
    single = compose_train(tmp_path / "single", "test=false")
    L.seed_everything(0)
    module = build_module(single)
    module.net.load_state_dict(load_network(last).state_dict())
    trainer = L.Trainer(
        accelerator="cpu", devices=1, logger=False, enable_progress_bar=False, enable_model_summary=False
    )
    result = trainer.validate(module, datamodule=hydra.utils.instantiate(single.data), verbose=False)[0]
    assert result["val/num_images"] == ddp_val["val/num_images"] > 0
    for name in ("AbsRel", "RMSE_log", "Delta1", "AuSE_AbsRel"):
        assert result[f"val/{name}"] == pytest.approx(ddp_val[f"val/{name}"], rel=1e-4), name


@pytest.mark.slow
def test_multirun_sweep_of_beta_in_a_subprocess(tmp_path):
    overrides = [o for o in TINY if not o.startswith("~")] + ["~callbacks.progress_bar"]
    command = [
        sys.executable,
        "train.py",
        "-m",
        "loss.beta=0.01,0.02",
        "trainer.fast_dev_run=1",
        "test=false",
        f"paths.log_dir={tmp_path}",
        f"paths.cache_dir={REPO / 'data_cache'}",
        *overrides,
    ]
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    runs = sorted(p for p in (tmp_path / "train" / "multiruns").glob("*/*") if p.is_dir())
    # Readable folders: job number and the overrides (paths excluded), e.g. "0_...,loss.beta=0.01,...".
    assert len(runs) == 2 and runs[0].name.startswith("0_") and runs[1].name.startswith("1_")
    assert "loss.beta=0.01" in runs[0].name and "loss.beta=0.02" in runs[1].name and "cache_dir" not in runs[0].name
    for run, beta in zip(runs, (0.01, 0.02)):
        assert OmegaConf.load(run / "config.yaml").loss.beta == beta
