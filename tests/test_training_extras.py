"""Training pictures reach file-based loggers; the SLURM launcher config composes; the test table's baselines."""

from __future__ import annotations

import pytest
import json

import cv2
import torch
from lightning.pytorch.loggers import CSVLogger
from reference.inputs import golden_inputs
from tests.helpers import compose_config, compose_train

from m4depthu.model import M4DepthU
from m4depthu.training.pictures import log_pictures, training_pictures
from m4depthu.training.run import fit_and_test


def test_training_pictures_are_written_for_a_csv_logger(tmp_path):
    batch = golden_inputs()
    torch.manual_seed(0)
    with torch.no_grad():
        outputs = M4DepthU(levels=4, encoder_channels=(8, 8, 8, 16))(
            batch["image"], batch["rotation"], batch["translation"], batch["focal"], batch["principal"], batch["new_traj"]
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
    cfg = compose_train(tmp_path, "trainer.max_steps=2", "trainer.val_check_interval=2", "trainer.limit_val_batches=12",
                        "trainer.limit_test_batches=16", "test_baselines=true")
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

    cfg = compose_train(tmp_path, "trainer.fast_dev_run=1", "test=false", "trainer.enable_model_summary=true",
                        "+callbacks.model_summary._target_=m4depthu.training.model_summary.ModelSummary")
    with caplog.at_level(logging.INFO):
        train(cfg)
    out = capsys.readouterr()
    text = out.out + out.err + caplog.text
    assert "Trainable params" in text and "M4DepthU" in text  # the summary is there
    assert "Total FLOPs" not in text  # Lightning's 0 (nothing counted) is not printed
    assert "litlogger" not in text and "LeafSpec" not in text
