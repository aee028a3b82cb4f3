"""The temporary file that a kill during a checkpoint save leaves is removed at the next start, in
the run's own checkpoint folder and in the folder of the checkpoint it resumes, and nothing else."""

from __future__ import annotations

import lightning as L
from lightning.pytorch.callbacks import Callback
from lightning.pytorch.demos.boring_classes import BoringModel

from m4depthu import result_files
from m4depthu.training.checkpoint_callback import RunCheckpoint, remove_stale_temporary_checkpoints

KEPT = ["last.ckpt", "step0000004-ause0.1234.ckpt", ".notes.tmp.ckpt", "a.k9j8h7g6.tmp.ckpt", ".last.k9j8h7g6.tmp.txt"]


def _left_by_kills(folder):
    """What kills during two saves leave (names as the atomic writer makes them), beside files to keep."""
    folder.mkdir(parents=True, exist_ok=True)
    stale = []
    for name in ("last.ckpt", "step0000004-ause0.1234.ckpt"):
        tmp = result_files.temporary_path(folder / name)  # the writer's own temporary name
        tmp.write_bytes(b"half a checkpoint")
        stale.append(tmp.name)
    for name in KEPT:
        (folder / name).write_bytes(b"x")
    return stale


def _names(folder):
    return sorted(p.name for p in folder.iterdir())


def test_only_the_atomic_writers_temporary_checkpoints_are_removed(tmp_path):
    stale = _left_by_kills(tmp_path)
    assert all(name.startswith(".") and name.endswith(".tmp.ckpt") for name in stale)
    removed = remove_stale_temporary_checkpoints(tmp_path)
    assert sorted(p.name for p in removed) == sorted(stale)
    assert _names(tmp_path) == sorted(KEPT)


def test_a_folder_a_live_run_holds_is_left_alone(tmp_path):
    import fcntl
    import os

    stale = _left_by_kills(tmp_path)
    fd = os.open(tmp_path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # what RunCheckpoint holds while it trains
        assert remove_stale_temporary_checkpoints(tmp_path) == []
        assert _names(tmp_path) == sorted([*KEPT, *stale])
    finally:
        os.close(fd)


class _LockSeen(Callback):
    def __init__(self, folder):
        self.folder, self.removed_during_training = folder, None

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        (self.folder / ".last.abcdefgh.tmp.ckpt").write_bytes(b"being written")
        self.removed_during_training = remove_stale_temporary_checkpoints(self.folder)


def test_a_start_cleans_its_folder_and_the_resumed_checkpoints_folder(tmp_path):
    mine, resumed = tmp_path / "new" / "checkpoints", tmp_path / "old" / "checkpoints"
    stale_mine, stale_resumed = _left_by_kills(mine), _left_by_kills(resumed)
    seen = _LockSeen(mine)
    trainer = L.Trainer(
        max_steps=1,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        callbacks=[RunCheckpoint(dirpath=mine), seen],
    )
    trainer.fit(BoringModel())
    assert seen.removed_during_training == []  # the live run's folder is locked: its own save is safe
    assert not set(stale_mine) & set(_names(mine)) and set(KEPT) <= set(_names(mine))
    assert set(stale_resumed) <= set(_names(resumed))  # not resumed from: not this run's
    # A run resuming a checkpoint of the old folder cleans that folder (its callback state names it).
    state = RunCheckpoint(dirpath=resumed).state_dict()
    RunCheckpoint(dirpath=tmp_path / "third").load_state_dict(state)
    assert _names(resumed) == sorted(KEPT)
