"""Test-only callbacks and a runner for interrupted trainings (tests/test_resume_*.py).

``KillAt`` stands in for a ``kill -9``: it raises :class:`SimulatedKill` at a chosen moment, which
Lightning passes through without saving anything (``save_on_exception`` is off), so the files on
disk are those a kill at that moment leaves (checkpoints are written atomically). Tests add it
through the ``callbacks`` config group, as a user would add a callback.
"""

from __future__ import annotations

from pathlib import Path

import torch
from lightning.pytorch.callbacks import Callback
from omegaconf import open_dict

from tests.helpers import compose_train

#: A tiny run: 12 steps in epochs of 5 batches, validated every 2 steps on 12 frames, 1 thread.
TINY_RUN = [
    "trainer.max_steps=12",
    "trainer.val_check_interval=2",
    "trainer.limit_train_batches=5",
    "trainer.limit_val_batches=12",
    "trainer.limit_test_batches=12",
    "test_baselines=false",
    "cpu_threads=1",
    "data.batch_size=1",
]


class SimulatedKill(Exception):
    """Raised by ``KillAt`` (a test's stand-in for SIGKILL)."""


class KillAt(Callback):
    """Raise ``SimulatedKill`` at ``trainer.global_step == step``: ``where="train"`` before that
    step's batch, ``"validation"`` in the middle of the validation after it, ``"save"`` after its
    top-k checkpoint is written and before ``last.ckpt`` is."""

    def __init__(self, step: int, where: str = "train") -> None:
        self.step, self.where = int(step), where
        self._saves = 0

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self.where == "train" and trainer.global_step == self.step:
            raise SimulatedKill(f"killed before step {self.step + 1}")

    def on_validation_batch_start(self, trainer, pl_module, batch, batch_idx, dataloader_idx=0) -> None:
        if self.where == "validation" and trainer.global_step == self.step and batch_idx == 3:
            raise SimulatedKill(f"killed in the validation of step {self.step}")

    def on_save_checkpoint(self, trainer, pl_module, checkpoint) -> None:
        if self.where == "save" and trainer.global_step == self.step:
            self._saves += 1
            if self._saves == 2:  # the top-k file is written, last.ckpt is being prepared
                raise SimulatedKill(f"killed between the checkpoints of step {self.step}")


class ScoreByStep(Callback):
    """Logs ``fake/score`` = ``scores[global_step]`` at each validation end (a monitor a test controls)."""

    def __init__(self, scores: dict) -> None:
        self.scores = {int(k): float(v) for k, v in scores.items()}

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        pl_module.log("fake/score", self.scores.get(trainer.global_step, 9.0))


def run_folder(root: Path, name: str) -> Path:
    """Where run ``name`` writes: a run folder of task ``train`` under ``root/logs``, as train.py's."""
    return root / "logs" / "train" / "runs" / name


def tiny_train(root: Path, name: str, *overrides: str, callbacks: dict | None = None):
    """``fit_and_test`` of a TINY_RUN in ``run_folder(root, name)`` (``paths.log_dir = root/logs``,
    where ``ckpt_path=auto`` looks); ``callbacks``: extra entries of the callbacks group. Returns the
    TrainingResult, or None when a ``KillAt`` stopped it."""
    from m4depthu.training.run import fit_and_test

    cfg = compose_train(run_folder(root, name), *TINY_RUN, *overrides)
    with open_dict(cfg):
        cfg.paths.log_dir = str(root / "logs")
        for key, entry in (callbacks or {}).items():
            cfg.callbacks[key] = entry
    try:
        return fit_and_test(cfg)
    except SimulatedKill:
        return None


def kill_at(step: int, where: str = "train") -> dict:
    """The callbacks entry of a ``KillAt``."""
    return {"kill": {"_target_": "tests.resume_kill.KillAt", "step": step, "where": where}}


def training_state(last: Path) -> dict:
    """Weights, optimizer state and loop counters of a ``last.ckpt``."""
    checkpoint = torch.load(last, map_location="cpu", weights_only=True)
    return {
        "state_dict": checkpoint["state_dict"],
        "optimizer_states": checkpoint["optimizer_states"],
        "global_step": checkpoint["global_step"],
        "epoch": checkpoint["epoch"],
    }


def assert_same(a, b, name: str = "") -> None:
    """Nested dicts/lists of tensors and plain values are equal (tensors bit for bit)."""
    if torch.is_tensor(a):
        assert torch.is_tensor(b) and a.dtype == b.dtype and torch.equal(a, b), name
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), name
        for key in a:
            assert_same(a[key], b[key], f"{name}.{key}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), name
        for index, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{name}.{index}")
    else:
        assert a == b, name
