"""Training pictures reach file-based loggers; the SLURM launcher config composes."""

from __future__ import annotations

import cv2
import torch
from hydra import compose, initialize_config_dir
from lightning.pytorch.loggers import CSVLogger
from reference_setup import golden_inputs
from train_helpers import CONF

from m4depthu.model import M4DepthU
from m4depthu.training.pictures import log_pictures, training_pictures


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
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("train", overrides=["hydra/launcher=slurm", "loss.beta=0.02"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith("SlurmLauncher")
    assert cfg.hydra.launcher.gpus_per_node == 1 and cfg.loss.beta == 0.02
