"""train.py experiment=finetune on a real recording: starts from a checkpoint's weights, trains with the
recipe data=tum_rgbd declares, ends with the test part beside its baselines and a calibrated checkpoint."""

from __future__ import annotations

import json

import pytest
import torch

from m4depthu.model.checkpoint import CheckpointError, read_checkpoint, save_network, trained_frame_spacing
from m4depthu.model.network import M4DepthU
from m4depthu.training.run import fit_and_test
from tests.data.recordings import SAMPLE_OPTIONS
from tests.helpers import compose_train

pytestmark = pytest.mark.slow


def _cfg(tmp_path, init, *extra):
    return compose_train(
        tmp_path,
        "experiment=finetune",
        *SAMPLE_OPTIONS,
        f"model.init_weights={init}",
        "data.image_size=[64,64]",
        "data.min_baseline=0",
        "data.frame_stride=2",
        "data.train_offsets=2",
        "trainer.max_steps=4",
        "trainer.val_check_interval=2",
        "cpu_threads=1",
        *extra,
    )


def test_a_fine_tuning_run_from_a_checkpoint(tmp_path):
    torch.manual_seed(0)
    start = M4DepthU(uncertainty_mode="relative")
    save_network(start, tmp_path / "start.ckpt")
    cfg = _cfg(tmp_path, tmp_path / "start.ckpt")
    assert cfg.data.schedule == "finetune" and cfg.model.optimizer.lr == 5e-4 and cfg.model.scheduler.warmup_steps == 30
    result = fit_and_test(cfg)
    table = json.loads((tmp_path / "test_baselines.json").read_text())
    assert len(table) == 4
    trained = next(k for k in table if k.startswith("finetune") and not k.endswith("calibrated on validation"))
    calibrated_row = f"{trained}, calibrated on validation"
    initial = "initial weights (start.ckpt, before fine-tuning)"
    constant = next(k for k in table if k.startswith("constant depth"))
    assert {trained, calibrated_row, initial, constant} == set(table)
    assert table[trained] == result.test_metrics and table[initial]["AbsRel"] != table[trained]["AbsRel"]
    assert table[calibrated_row]["AbsRel"] == table[trained]["AbsRel"]  # calibration changes the uncertainty only
    assert table[calibrated_row]["NLL"] != table[trained]["NLL"]
    best = read_checkpoint(result.best_checkpoint)
    assert trained_frame_spacing(best) == {"min_baseline": 0.0, "frame_stride": 2}
    calibrated = result.best_checkpoint.replace(".ckpt", ".calibrated.ckpt")
    assert read_checkpoint(calibrated)["m4depthu"]["uncertainty_calibration"]["uncertainty_mode"] == "relative"
    # 10 test frames, every 2nd: 5 streamed, the first not scored
    assert table[initial]["num_images"] == table[trained]["num_images"] == table[constant]["num_images"] == 4


def test_a_checkpoint_of_the_other_mode_is_refused_before_anything_is_written(tmp_path):
    save_network(M4DepthU(uncertainty_mode="probabilistic"), tmp_path / "uz.ckpt")
    with pytest.raises(CheckpointError, match="uncertainty_mode 'probabilistic'"):
        fit_and_test(_cfg(tmp_path, tmp_path / "uz.ckpt"))
    assert not (tmp_path / "checkpoints").exists()
