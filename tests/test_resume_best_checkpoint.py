"""A run resumed with ckpt_path=auto into a new run folder selects its best checkpoint among all
the checkpoints of the training, those saved before the interruption included."""

from __future__ import annotations

import pytest

from m4depthu.training.checkpoint_callback import RunCheckpoint
from tests.resume_kill import kill_at, run_folder, tiny_train

# The best score comes before the kill (step 4), then only worse ones.
SCORES = {2: 3.0, 4: 1.0, 6: 2.5, 8: 2.0}
CONTROLLED = [
    "trainer.max_steps=8",
    "data.image_size=[32,32]",
    "model.net.levels=4",
    "callbacks.model_checkpoint.monitor=fake/score",
    "callbacks.model_checkpoint.filename='step{step:07d}'",
]


def _score():
    return {"score": {"_target_": "tests.resume_kill.ScoreByStep", "scores": SCORES}}


@pytest.mark.slow
def test_a_resumed_run_keeps_the_best_checkpoint_saved_before_the_kill(tmp_path):
    whole = tiny_train(tmp_path / "a", "whole", *CONTROLLED, callbacks=_score())
    assert whole.best_checkpoint.endswith("step0000004.ckpt") and whole.best_score == 1.0

    assert tiny_train(tmp_path / "b", "killed", *CONTROLLED, callbacks={**_score(), **kill_at(5)}) is None
    first = run_folder(tmp_path / "b", "killed") / "checkpoints"
    before = {p.name: p.stat().st_mtime_ns for p in first.iterdir()}
    assert "step0000004.ckpt" in before and "last.ckpt" in before
    resumed = tiny_train(tmp_path / "b", "resumed", *CONTROLLED, "ckpt_path=auto", callbacks=_score())
    assert resumed.best_checkpoint == str(first / "step0000004.ckpt") and resumed.best_score == 1.0
    assert resumed.test_metrics == whole.test_metrics
    # The first run's checkpoints stay as they were (none is another folder's to delete).
    assert {p.name: p.stat().st_mtime_ns for p in first.iterdir()} == before


def test_the_state_key_is_lightnings():
    from lightning.pytorch.callbacks import ModelCheckpoint

    ours = RunCheckpoint(monitor="val/x", mode="min")
    assert ours.state_key == ModelCheckpoint(monitor="val/x", mode="min").state_key  # old checkpoints restore


def test_selection_is_restored_from_another_folder_without_files_that_are_gone(tmp_path):
    import torch

    old = tmp_path / "old"
    old.mkdir()
    (old / "a.ckpt").write_bytes(b"x")
    (old / "b.ckpt").write_bytes(b"x")
    state = RunCheckpoint(dirpath=old, monitor="val/x", mode="min", save_top_k=2).state_dict()
    state.update(
        best_k_models={str(old / "a.ckpt"): torch.tensor(2.0), str(old / "b.ckpt"): torch.tensor(1.0)},
        best_model_path=str(old / "b.ckpt"),
        best_model_score=torch.tensor(1.0),
        kth_best_model_path=str(old / "a.ckpt"),
        kth_value=torch.tensor(2.0),
    )
    new = RunCheckpoint(dirpath=tmp_path / "new", monitor="val/x", mode="min", save_top_k=2)
    new.load_state_dict(state)
    assert new.best_model_path == str(old / "b.ckpt") and float(new.best_model_score) == 1.0
    assert new.kth_best_model_path == str(old / "a.ckpt") and len(new.best_k_models) == 2
    (old / "b.ckpt").unlink()
    again = RunCheckpoint(dirpath=tmp_path / "new", monitor="val/x", mode="min", save_top_k=2)
    with pytest.warns(UserWarning, match="1 earlier checkpoints no longer exist"):
        again.load_state_dict(state)
    assert again.best_model_path == str(old / "a.ckpt") and list(again.best_k_models) == [str(old / "a.ckpt")]
