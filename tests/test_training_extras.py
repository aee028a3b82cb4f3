"""Training pictures reach file-based loggers, and wandb without a size warning; a wandb run name per
multirun job; the SLURM launcher config composes; the test table's baselines."""

from __future__ import annotations

import json
import logging

import cv2
import numpy as np
import pytest
import torch
from hydra.core.hydra_config import HydraConfig
from lightning.pytorch.loggers import CSVLogger

from m4depthu.loggers import log_pictures
from m4depthu.model import M4DepthU
from m4depthu.training.pictures import training_pictures
from m4depthu.training.run import fit_and_test
from reference.inputs import golden_inputs
from tests.helpers import compose_config, compose_train


def test_training_pictures_are_written_for_a_csv_logger(tmp_path):
    batch = golden_inputs()
    torch.manual_seed(0)
    with torch.no_grad():
        outputs = M4DepthU(levels=4, encoder_channels=(8, 8, 8, 16))(
            batch["image"],
            batch["rotation"],
            batch["translation"],
            batch["focal"],
            batch["principal"],
            batch["new_traj"],
        )
    pictures = training_pictures(batch, outputs)
    assert pictures["rgb_gt_estimate_uncertainty"].shape == (128, 4 * 128 + 3 * 2, 3)  # 4 panels, 3 gaps
    assert pictures["depth_per_level"].shape[1] == 4 * 128 + 3 * 2
    logger = CSVLogger(tmp_path)
    log_pictures(logger, "train/pictures", pictures, step=7)
    files = sorted((tmp_path / "lightning_logs" / "version_0" / "pictures").glob("*.png"))
    assert [f.name for f in files] == ["step0000007_depth_per_level.png", "step0000007_rgb_gt_estimate_uncertainty.png"]
    assert cv2.imread(str(files[1])).shape == pictures["rgb_gt_estimate_uncertainty"].shape


def test_slurm_launcher_config_composes():
    cfg = compose_config("train", ["hydra/launcher=slurm", "loss.beta=0.02"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith("SlurmLauncher")
    assert cfg.hydra.launcher.gpus_per_node == 1 and cfg.loss.beta == 0.02


@pytest.mark.slow
def test_the_test_table_shows_the_untrained_network_and_random_orderings(tmp_path):
    """train() with test_baselines: the kept checkpoint, the seed's untrained network, and under each
    the AuSE of a random ordering of its own predictions (test_baselines.json, test_metrics.md)."""
    cfg = compose_train(
        tmp_path,
        "trainer.max_steps=2",
        "trainer.val_check_interval=2",
        "trainer.limit_val_batches=12",
        "trainer.limit_test_batches=16",
        "test_baselines=true",
    )
    result = fit_and_test(cfg)
    metrics = result.test_metrics
    # The value train.py hands to a sweeper: the best monitored validation score, that of the kept checkpoint.
    import torch

    kept = torch.load(result.best_checkpoint, weights_only=True)
    monitor = cfg.callbacks.model_checkpoint.monitor
    assert monitor == "val/AbsRel_plus_AuSE"
    state = next(v for k, v in kept["callbacks"].items() if k.startswith("ModelCheckpoint"))
    assert result.best_score == pytest.approx(float(state["best_model_score"]))
    table = json.loads((tmp_path / "test_baselines.json").read_text())
    trained_label, untrained_label = list(table)
    assert "best checkpoint: step 2" in trained_label and untrained_label == "untrained network (seed 42)"
    for row in table.values():
        assert {"AbsRel", "AuSE_AbsRel", "RandomAuSE_AbsRel", "RandomAuSE_RMSE_log", "RandomAuSE_Delta"} <= set(row)
    assert table[trained_label] == metrics
    assert table[untrained_label]["AbsRel"] != metrics["AbsRel"]  # other weights, same frames
    markdown = (tmp_path / "test_metrics.md").read_text()
    assert markdown.count("random uncertainty") == 2 and "untrained network (seed 42)" in markdown


def test_training_output_has_no_advertisement_and_no_zero_flops(tmp_path, capsys, caplog):
    import logging

    from m4depthu.training.run import train

    cfg = compose_train(
        tmp_path,
        "trainer.fast_dev_run=1",
        "test=false",
        "trainer.enable_model_summary=true",
        "+callbacks.model_summary._target_=m4depthu.training.model_summary.ModelSummary",
    )
    with caplog.at_level(logging.INFO):
        train(cfg)
    out = capsys.readouterr()
    text = out.out + out.err + caplog.text
    assert "Trainable params" in text and "M4DepthU" in text  # the summary is there
    assert "Total FLOPs" not in text  # Lightning's 0 (nothing counted) is not printed
    assert "litlogger" not in text and "LeafSpec" not in text


@pytest.fixture
def hydra_job():
    """Set Hydra's job config as a launcher does (restored afterwards)."""
    previous = HydraConfig.instance().cfg

    def set_job(cfg):
        HydraConfig.instance().set_config(cfg)

    yield set_job
    HydraConfig.instance().cfg = previous


def test_wandb_run_name_is_the_task_for_a_single_run_and_the_job_for_a_multirun(hydra_job):
    HydraConfig.instance().cfg = None  # no Hydra (tests, the Python API)
    cfg = compose_config("train")
    assert cfg.logger.wandb.name == "train" and cfg.logger.wandb.group is None
    single = compose_config("train", ["loss.beta=0.02", "hydra.mode=RUN"], return_hydra_config=True)
    hydra_job(single)
    assert single.logger.wandb.name == "train" and single.logger.wandb.group is None
    names, groups = [], []
    for num, beta in enumerate((0.01, 0.02)):
        job = compose_config(
            "train",
            [
                f"loss.beta={beta}",
                "hydra.mode=MULTIRUN",
                f"hydra.job.num={num}",
                "hydra.sweep.dir=outputs/train/multiruns/2026-12-15_10-00-00",
            ],
            return_hydra_config=True,
        )
        hydra_job(job)
        names.append(job.logger.wandb.name)
        groups.append(job.logger.wandb.group)
    # The name of each job's sweep folder (hydra/default.yaml: sweep.subdir), one group per sweep.
    assert names == ["train/0_loss.beta=0.01", "train/1_loss.beta=0.02"]
    assert groups == ["train/2026-12-15_10-00-00"] * 2


class WandbLogger:
    """Stands in for Lightning's (log_pictures dispatches on the class name): records log_image."""

    def __init__(self):
        self.calls = []

    def log_image(self, key, images, step=None, **kwargs):
        self.calls.append((key, images, kwargs, step))


def default_network_pictures(size: int = 64, levels: int = 6):
    """Training pictures of a 6-level network as the default's (outputs as the network gives them:
    per frame, per level, finest first): 4 panels and 6 levels, two sizes."""
    generator = torch.Generator().manual_seed(0)
    batch = {
        "image": torch.rand(2, 3, 3, size, size, generator=generator),
        "depth": 1 + 10 * torch.rand(2, 3, 1, size, size, generator=generator),
    }
    outputs = [
        [
            {
                "depth": 1 + 10 * torch.rand(2, 1, size >> level, size >> level, generator=generator),
                "rel_uncertainty_para": torch.rand(2, 1, size >> level, size >> level, generator=generator),
            }
            for level in range(levels)
        ]
        for _ in range(3)
    ]
    pictures = training_pictures(batch, outputs)
    assert len({p.shape for p in pictures.values()}) == 2  # what made wandb warn
    return pictures


def test_wandb_gets_one_size_per_logged_list_of_training_pictures():
    pictures = default_network_pictures()
    logger = WandbLogger()
    log_pictures(logger, "train/pictures", pictures, step=3)
    assert [call[0] for call in logger.calls] == [f"train/pictures/{caption}" for caption in pictures]
    for key, images, kwargs, step in logger.calls:
        assert len({np.asarray(image).shape for image in images}) == 1, key
        assert step == 3 and kwargs["caption"] == [key.rsplit("/", 1)[1]]


@pytest.mark.slow
def test_a_real_offline_wandb_run_logs_the_pictures_without_a_size_warning(tmp_path, monkeypatch, caplog):
    from lightning.pytorch.loggers import WandbLogger as LightningWandbLogger

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    logger = LightningWandbLogger(project="m4depthu-test", save_dir=str(tmp_path), offline=True)
    try:
        with caplog.at_level(logging.WARNING):
            log_pictures(logger, "train/pictures", default_network_pictures(), step=1)
    finally:
        logger.experiment.finish()
    assert "sizes do not match" not in caplog.text
    assert len(list(tmp_path.glob("wandb/offline-run-*/files/media/images/train/pictures/*.png"))) == 2
