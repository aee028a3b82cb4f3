"""A finished run scored afterwards on its validation or test flights, beside its untrained network
(m4depthu.training.finished_run: how a recipe is chosen without reading the test flights)."""

from __future__ import annotations

import json
from pathlib import Path

import lightning as L
import pytest
import torch

from m4depthu.errors import UserError
from m4depthu.training.finished_run import best_checkpoint, evaluate_finished_run, main
from m4depthu.training.run import build_module, fit_and_test
from tests.helpers import compose_train


@pytest.mark.slow
def test_a_finished_run_is_scored_as_train_py_scores_it(tmp_path):
    cfg = compose_train(
        tmp_path,
        "trainer.max_steps=4",
        "trainer.val_check_interval=2",
        "trainer.limit_val_batches=10",
        "trainer.limit_test_batches=12",
        "test_baselines=true",
        "cpu_threads=1",
    )
    result = fit_and_test(cfg)
    assert best_checkpoint(tmp_path) == Path(result.best_checkpoint) and "step" in result.best_checkpoint
    # On the test flights: exactly train.py's own table, so the untrained network is the run's initial one.
    table = json.loads((tmp_path / "test_baselines.json").read_text())
    trained_row, untrained_row = table.values()
    scored = evaluate_finished_run(tmp_path, "test", threads=1)
    assert scored["trained"] == trained_row and scored["untrained"] == untrained_row
    # On the validation flights: the frames validation scored (its Eigen metrics; AuSE there is subsampled).
    on_val = evaluate_finished_run(tmp_path, "val", threads=1)
    L.seed_everything(cfg.seed, verbose=False)
    import hydra

    module = build_module(cfg)
    validated = L.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False, limit_val_batches=10).validate(
        module, datamodule=hydra.utils.instantiate(cfg.data), ckpt_path=result.best_checkpoint, verbose=False
    )[0]
    assert on_val["trained"]["AbsRel"] == pytest.approx(float(validated["val/AbsRel"]), rel=1e-6)
    assert on_val["trained"]["AbsRel"] != scored["trained"]["AbsRel"]
    assert {"RandomAuSE_AbsRel", "RandomAuSE_RMSE_log", "RandomAuSE_Delta"} <= set(on_val["untrained"])


def test_bad_run_folders_are_named(tmp_path, capsys):
    with pytest.raises(UserError, match="config.yaml: missing"):
        evaluate_finished_run(tmp_path, "val")
    with pytest.raises(UserError, match="split='train'"):
        evaluate_finished_run(tmp_path, "train")
    with pytest.raises(UserError, match="no last.ckpt"):
        best_checkpoint(tmp_path)
    (tmp_path / "checkpoints").mkdir()
    torch.save(
        {"callbacks": {"ModelCheckpoint{'monitor': 'x'}": {"best_model_path": str(tmp_path / "gone.ckpt")}}},
        tmp_path / "checkpoints" / "last.ckpt",
    )
    with pytest.raises(UserError, match="gone.ckpt, which does not exist"):
        best_checkpoint(tmp_path)
    assert main([str(tmp_path)]) == 2 and "config.yaml: missing" in capsys.readouterr().err
