"""data.global_batch_size, model.lr_scaling and the world size they are resolved with."""

from __future__ import annotations

import subprocess
import sys

import pandas as pd
import pytest
import torch
from omegaconf import OmegaConf

from m4depthu.training.global_batch import (
    GlobalBatchError,
    apply_global_batch,
    resolve_global_batch,
    startup_lines,
    world_size,
)
from m4depthu.training.run import build_module, train
from tests.helpers import REPO, TINY, compose_config, compose_train

PAPER_DDP = ("experiment=paper_midair_urho", "trainer=ddp")


def test_the_paper_global_batch_of_3_on_3_gpus_is_1_per_device():
    cfg = compose_config("train", [*PAPER_DDP, "trainer.devices=3", "data.global_batch_size=3"])
    batch = apply_global_batch(cfg)
    assert (batch.per_device, batch.devices, batch.size) == (1, 3, 3)
    assert cfg.data.batch_size == 1 and cfg.data.global_batch_size == 3  # what the run's config records
    assert startup_lines(batch, cfg) == ["global batch: 3 = 1 per device x 3 devices"]


def test_a_global_batch_the_devices_do_not_divide_is_refused_in_one_line():
    cfg = compose_config("train", [*PAPER_DDP, "trainer.devices=2", "data.global_batch_size=3"])
    with pytest.raises(
        GlobalBatchError,
        match=r"^data\.global_batch_size=3 is not a multiple of 2 devices x 1 accumulated "
        r"batch = 2: .*data\.global_batch_size=null",
    ) as caught:
        apply_global_batch(cfg)
    assert "\n" not in str(caught.value)
    assert cfg.data.batch_size == 3  # nothing written


def test_without_a_global_batch_each_device_takes_data_batch_size():
    cfg = compose_config("train", [*PAPER_DDP, "trainer.devices=4"])
    batch = apply_global_batch(cfg)
    assert startup_lines(batch, cfg) == ["global batch: 12 = 3 per device x 4 devices"]
    assert cfg.data.global_batch_size == 12


def test_accumulated_batches_count_in_the_global_batch():
    cfg = compose_config(
        "train", [*PAPER_DDP, "trainer.devices=2", "trainer.accumulate_grad_batches=3", "data.global_batch_size=12"]
    )
    batch = apply_global_batch(cfg)
    assert (batch.per_device, batch.size) == (2, 12)
    assert batch.describe() == "global batch: 12 = 2 per device x 2 devices x 3 accumulated batches"


def test_a_batch_size_typed_beside_a_contradicting_global_batch_is_refused():
    cfg = compose_config("train", [*PAPER_DDP, "trainer.devices=3", "data.global_batch_size=3"])
    assert resolve_global_batch(cfg, command_line_batch_size=1).per_device == 1  # the same thing twice
    with pytest.raises(GlobalBatchError, match=r"^data\.batch_size=2 contradicts data\.global_batch_size=3"):
        resolve_global_batch(cfg, command_line_batch_size=2)


@pytest.mark.parametrize("scaling, factor", [("none", 1.0), ("linear", 4.0), ("sqrt", 2.0)])
def test_lr_scaling_scales_the_optimizer_rate_with_the_global_batch(scaling, factor):
    cfg = compose_config(
        "train",
        [
            *PAPER_DDP,
            "trainer.devices=4",
            f"model.lr_scaling={scaling}",
            "model.net.levels=2",
            "+model.net.encoder_channels=[8,8]",
        ],
    )
    batch = apply_global_batch(cfg)  # 12 = 3 x 4 devices; reference 3
    assert batch.lr_factor == factor
    configured = build_module(cfg).configure_optimizers()
    optimizer = configured["optimizer"] if isinstance(configured, dict) else configured
    assert optimizer.param_groups[0]["lr"] == pytest.approx(1e-4 * factor)
    if scaling != "none":
        assert startup_lines(batch, cfg)[1].startswith(
            f"learning rate: 0.0001 x {factor:g} = {1e-4 * factor:g} (model.lr_scaling={scaling}"
        )


def test_an_unknown_lr_scaling_is_refused():
    cfg = compose_config("train", ["model.lr_scaling=quadratic"])
    with pytest.raises(GlobalBatchError, match=r"^model\.lr_scaling='quadratic': expected one of none, linear, sqrt$"):
        apply_global_batch(cfg)


@pytest.mark.parametrize(
    "devices, accelerator, nodes, expected",
    [
        (3, "gpu", 1, 3),
        ([0, 2], "gpu", 1, 2),
        ("0,1,", "gpu", 1, 2),
        ("4", "gpu", 2, 8),
        ("auto", "cpu", 1, 1),
        (2, "cpu", 1, 2),
    ],
)
def test_world_size_is_devices_times_nodes(devices, accelerator, nodes, expected):
    assert world_size({"devices": devices, "accelerator": accelerator, "num_nodes": nodes}) == expected


def test_world_size_of_all_devices():
    with pytest.raises(GlobalBatchError, match=r"^trainer\.devices=-1 with the CPU"):
        world_size({"devices": -1, "accelerator": "cpu"})
    visible = torch.cuda.device_count()
    if visible:
        assert world_size({"devices": -1, "accelerator": "gpu"}) == visible
    else:
        with pytest.raises(GlobalBatchError, match=r"no cuda device is visible"):
            world_size({"devices": -1, "accelerator": "gpu"})
    with pytest.raises(GlobalBatchError, match=r"^trainer\.devices=0"):
        world_size({"devices": 0, "accelerator": "cpu"})


@pytest.mark.slow
def test_two_cpu_processes_keep_the_global_batch_and_log_it(tmp_path, capsys):
    cfg = compose_train(
        tmp_path,
        "trainer=ddp_cpu",
        "model.net.levels=4",
        "+model.net.encoder_channels=[8,8,8,16]",
        "data.global_batch_size=4",
        "trainer.accumulate_grad_batches=2",
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "trainer.limit_val_batches=2",
        "test=false",
        "callbacks.model_checkpoint.monitor=null",
        "callbacks.model_checkpoint.save_top_k=1",
    )
    assert cfg.data.batch_size == 2  # TINY's, replaced by 4 / (2 processes x 2 batches)
    train(cfg)
    assert "global batch: 4 = 1 per device x 2 devices x 2 accumulated batches" in capsys.readouterr().out
    recorded = OmegaConf.load(tmp_path / "config.yaml")
    assert recorded.data.batch_size == 1 and recorded.data.global_batch_size == 4
    metrics = pd.read_csv(next((tmp_path / "csv").glob("**/metrics.csv")))
    logged = metrics["train/global_batch_size"].dropna()
    assert len(logged) > 0 and (logged == 4).all()  # measured in training_step: batch x ranks x accumulation
    assert torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] == 2


@pytest.mark.slow
def test_train_py_refuses_a_global_batch_the_devices_do_not_divide(tmp_path):
    overrides = [o for o in TINY if not o.startswith("~")] + ["~callbacks.progress_bar"]
    command = [
        sys.executable,
        "train.py",
        "trainer=ddp_cpu",
        "data.global_batch_size=3",
        f"paths.log_dir={tmp_path}",
        f"paths.cache_dir={REPO / 'data_cache'}",
        *overrides,
    ]
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr[-2000:]
    assert (
        done.stderr.strip()
        .splitlines()[-1]
        .startswith(
            "train.py: error: data.global_batch_size=3 is not a multiple of 2 devices x 1 accumulated batch = 2"
        )
    )
    assert not list((tmp_path / "train").glob("runs/*/config.yaml"))
