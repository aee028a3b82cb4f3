"""A diverged run names the checkpoints it wrote (or says none was) and exits with status 2."""

from __future__ import annotations

import sys

import pytest

from m4depthu.training.module import M4DepthULitModule, TrainingDiverged
from m4depthu.training.run import checkpoints_written, fit_and_test
from tests.helpers import compose_train


def test_the_checkpoints_written_are_named(tmp_path):
    assert checkpoints_written(tmp_path / "checkpoints") == "no checkpoint was written"
    (tmp_path / "checkpoints").mkdir()
    for name in ("last.ckpt", "step0000004-ause0.5000.ckpt", ".last.x.tmp.ckpt"):
        (tmp_path / "checkpoints" / name).write_bytes(b"")
    assert checkpoints_written(tmp_path / "checkpoints") == (
        f"checkpoints written before it: last.ckpt, step0000004-ause0.5000.ckpt in {tmp_path / 'checkpoints'}"
    )


@pytest.mark.slow
def test_a_run_diverging_before_any_checkpoint_says_none_was_written(tmp_path, monkeypatch):
    monkeypatch.setattr(M4DepthULitModule, "_gradients_finite", lambda self: False)
    cfg = compose_train(
        tmp_path,
        "model.max_consecutive_skipped_steps=1",
        "trainer.max_steps=5",
        "trainer.val_check_interval=4",
        "test=false",
        "data.batch_size=1",
        "cpu_threads=torch",
        "model.net.levels=2",
        "data.image_size=[32,32]",
    )
    with pytest.raises(TrainingDiverged) as error:
        fit_and_test(cfg)
    message = str(error.value)
    assert "1 consecutive steps had a non-finite" in message and message.endswith("no checkpoint was written")
    assert "hold the weights" not in message


def test_train_py_exits_with_status_2_on_divergence(tmp_path, monkeypatch, capsys):
    from hydra.core.global_hydra import GlobalHydra

    import m4depthu.training.run as run
    from m4depthu.cli import train_main

    def diverge(cfg):
        raise TrainingDiverged("training diverged: 3 consecutive steps ...; no checkpoint was written")

    monkeypatch.setattr(run, "fit_and_test", diverge)
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "train.py",
            f"hydra.run.dir={tmp_path / 'run'}",
            "hydra/job_logging=none",
            "hydra/hydra_logging=none",
            "logger=csv",
        ],
    )
    try:
        with pytest.raises(SystemExit) as exit_:
            train_main()
    finally:
        GlobalHydra.instance().clear()
    assert exit_.value.code == 2
    assert capsys.readouterr().err.splitlines() == [
        "train.py: error: training diverged: 3 consecutive steps ...; no checkpoint was written"
    ]
