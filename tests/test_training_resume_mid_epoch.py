"""A run killed in the middle of an epoch resumes bit-identically (CPU), and checkpoints are
written atomically."""

from __future__ import annotations

import errno
import os
import stat

import hydra
import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint

from m4depthu.data.resumable_loader import ResumableDataLoader
from m4depthu.errors import DiskFullError
from m4depthu.training.checkpoint_io import AtomicCheckpointIO
from m4depthu.training.run import build_module, build_trainer
from tests.helpers import compose_train


class RecordLosses(Callback):
    def __init__(self):
        self.losses = []

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        self.losses.append(float(outputs["loss"] if isinstance(outputs, dict) else outputs))


def _fit(cfg, max_steps, folder, ckpt_path=None):
    L.seed_everything(cfg.seed, workers=True)
    datamodule = hydra.utils.instantiate(cfg.data)
    module = build_module(cfg)
    record = RecordLosses()
    every_3 = ModelCheckpoint(
        dirpath=folder, filename="step{step}", every_n_train_steps=3, save_top_k=-1, save_last=True
    )
    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=max_steps,
        limit_val_batches=0,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[every_3, record],
        num_sanity_val_steps=0,
        plugins=[AtomicCheckpointIO()],
    )
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
    return trainer, module, record.losses


@pytest.fixture
def one_thread():
    # With 2 threads beside another busy process, some CPU kernels reduce in a varying order
    # (weights differ by ~3e-7 after 7 steps between two identical runs); 1 thread is exact.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.slow
def test_a_run_killed_mid_epoch_resumes_bit_identically(tmp_path, one_thread):
    # With augmentation on: its random draws are a function of (seed, epoch, window) as well.
    cfg = compose_train(tmp_path, "data.batch_size=1", "data.augment=true")
    trainer_a, module_a, losses_a = _fit(cfg, 7, tmp_path / "a")
    epoch_length = trainer_a.num_training_batches
    assert epoch_length > 7  # steps 3 and 6 are in the middle of epoch 0
    assert isinstance(trainer_a.train_dataloader, ResumableDataLoader)
    # What a kill -9 after step 3 leaves on disk: the step-3 checkpoint, written mid-epoch.
    mid = tmp_path / "a" / "stepstep=3.ckpt"
    saved = torch.load(mid, weights_only=True)
    assert saved["global_step"] == 3
    assert saved["loops"]["fit_loop"]["state_dict"]["combined_loader"] == [{"epoch": 0, "batches": 3}]

    trainer_b, module_b, losses_b = _fit(cfg, 7, tmp_path / "b", ckpt_path=str(mid))
    assert trainer_b.global_step == 7
    assert losses_b == losses_a[3:]  # the same batches, in the same order, from step 4 on
    for (name, a), (_, b) in zip(module_a.net.state_dict().items(), module_b.net.state_dict().items()):
        assert torch.equal(a, b), name
    state_a = module_a.optimizers().optimizer.state_dict()["state"]
    state_b = module_b.optimizers().optimizer.state_dict()["state"]
    for key in state_a:
        for field in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(state_a[key][field], state_b[key][field]), (key, field)


def test_the_loader_skips_only_within_the_epoch_it_was_saved_in(tmp_path):
    cfg = compose_train(tmp_path, "data.batch_size=2")
    datamodule = hydra.utils.instantiate(cfg.data)
    datamodule.setup("fit")
    loader = datamodule.train_dataloader()
    loader.sampler.set_epoch(0)
    full = [batch["image"] for batch in loader]
    loader.load_state_dict({"epoch": 0, "batches": 2})
    resumed = [batch["image"] for batch in loader]
    assert len(resumed) == len(full) - 2 and all(torch.equal(a, b) for a, b in zip(resumed, full[2:]))
    assert loader.state_dict() == {"epoch": 0, "batches": len(full)}
    assert len([batch for batch in loader]) == len(full)  # the resume point is used once
    loader.load_state_dict({"epoch": 0, "batches": 2})
    loader.sampler.set_epoch(1)  # saved at the end of epoch 0: epoch 1 starts from its beginning
    assert len([batch for batch in loader]) == len(full)
    with pytest.raises(ValueError, match="not a ResumableDataLoader state"):
        loader.load_state_dict({"batch": 3})


def test_train_saves_checkpoints_through_the_atomic_writer(tmp_path):
    cfg = compose_train(tmp_path)
    trainer = build_trainer(cfg, [], [])
    assert isinstance(trainer.strategy.checkpoint_io, AtomicCheckpointIO)


def test_a_failed_checkpoint_save_leaves_the_previous_file_intact(tmp_path, monkeypatch):
    path = tmp_path / "checkpoints" / "last.ckpt"
    io = AtomicCheckpointIO()
    io.save_checkpoint({"global_step": 1}, path)
    before = path.read_bytes()

    def disk_full(obj, target):
        with open(target, "wb") as handle:
            handle.write(b"half a checkpoint")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", disk_full)
    with pytest.raises(DiskFullError, match=f"disk full at {path}"):  # a user error (m4depthu.errors)
        io.save_checkpoint({"global_step": 2}, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.ckpt"]  # no temporary file left
    monkeypatch.undo()
    assert torch.load(path, weights_only=True)["global_step"] == 1


def test_written_files_get_the_mode_open_would_give(tmp_path):
    from m4depthu import result_files

    old = os.umask(0o022)
    try:
        result_files.write_text(tmp_path / "a.txt", "x")
        result_files.save_torch({"a": 1}, tmp_path / "b.ckpt")
        with open(tmp_path / "plain.txt", "w") as handle:
            handle.write("x")
        os.umask(0o077)
        result_files.write_json(tmp_path / "c.json", {"a": 1})
    finally:
        os.umask(old)
    mode = lambda name: stat.S_IMODE((tmp_path / name).stat().st_mode)  # noqa: E731
    assert mode("a.txt") == mode("b.ckpt") == mode("plain.txt") == 0o644
    assert mode("c.json") == 0o600
