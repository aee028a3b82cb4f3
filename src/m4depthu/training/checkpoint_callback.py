"""The checkpoint callback of train.py: Lightning's ``ModelCheckpoint``, resumable across run folders.

Every ``train.py`` start writes into a new run folder, so a resumed run's checkpoint folder is not
the one its checkpoint was saved from. Lightning's ``ModelCheckpoint`` then forgets the scores of
the checkpoints saved before the interruption (it restores them only into the same folder), and
the resumed run would select its best checkpoint among the new ones only. ``RunCheckpoint``
restores them whatever the folder, so that a resumed run selects exactly as an uninterrupted one;
checkpoints in another run's folder are never deleted (Lightning removes only files of its own
folder), so the restored best checkpoint stays where it was written.

``last.ckpt`` always holds the newest state: Lightning rewrites it only together with a top-k
checkpoint, so after a validation whose score is not among the best ``save_top_k`` it would keep an
older step, and a finished run's ``last.ckpt`` would not hold its final weights. ``RunCheckpoint``
writes it after every validation and at the end of training whenever nothing was saved at that step.

It also holds a lock on its checkpoint folder while it trains, and at each start removes the
temporary files that an interrupted atomic save left (``m4depthu.result_files``) in its folder
and in the folder of the checkpoint it resumes from, unless a live run holds that folder.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.trainer.states import TrainerFn

try:
    import fcntl
except ImportError:  # not POSIX: no lock, and only folders no run writes into are cleaned
    fcntl = None  # type: ignore[assignment]

#: Temporary files of ``result_files.temporary_path`` for a ``.ckpt`` destination:
#: ``.<stem>.<8 random characters of mkstemp>.tmp.ckpt``.
STALE_TEMPORARY = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp\.ckpt$")


def _is_local(path: str | os.PathLike[str] | None) -> bool:
    return path is not None and "://" not in str(path)


def _try_lock(folder: Path) -> int | None:
    """An open descriptor of ``folder`` holding an exclusive ``flock``, or None if another process
    holds it (or the folder cannot be opened or locked)."""
    if fcntl is None:
        return None
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def remove_stale_temporary_checkpoints(folder: str | Path) -> list[Path]:
    """Remove the temporary checkpoint files (:data:`STALE_TEMPORARY`) in ``folder`` that no live
    run is writing: only when no process holds the folder's lock (``RunCheckpoint`` holds it while
    it trains). Returns the files removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    fd = _try_lock(folder)
    if fd is None:
        return []
    try:
        removed = []
        for path in folder.iterdir():
            if STALE_TEMPORARY.match(path.name) and path.is_file():
                path.unlink(missing_ok=True)
                removed.append(path)
        return removed
    finally:
        os.close(fd)


class RunCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` (same arguments) whose best-checkpoint selection survives a resume into
    another folder; see the module docstring."""

    _lock_fd: int | None = None
    _step_saved: int | None = None  # the global step of this callback's newest checkpoint

    @property
    def state_key(self) -> str:
        # The state key of Lightning's class: checkpoints written with either class resume into both.
        key = super().state_key
        return (
            "ModelCheckpoint" + key[len(type(self).__qualname__) :] if key.startswith(type(self).__qualname__) else key
        )

    def setup(self, trainer: Any, pl_module: Any, stage: str) -> None:
        super().setup(trainer, pl_module, stage)
        if stage != "fit" or not trainer.is_global_zero or not _is_local(self.dirpath):
            return
        folder = Path(self.dirpath)  # type: ignore[arg-type]
        folder.mkdir(parents=True, exist_ok=True)
        remove_stale_temporary_checkpoints(folder)
        self._release()
        self._lock_fd = _try_lock(folder)

    def on_save_checkpoint(self, trainer: Any, pl_module: Any, checkpoint: dict[str, Any]) -> None:
        # Every checkpoint of the run passes here (top-k and last alike, on every rank).
        self._step_saved = trainer.global_step
        super().on_save_checkpoint(trainer, pl_module, checkpoint)

    def on_validation_end(self, trainer: Any, pl_module: Any) -> None:
        super().on_validation_end(trainer, pl_module)
        self._keep_last_current(trainer)

    def on_train_end(self, trainer: Any, pl_module: Any) -> None:
        # Instead of Lightning's rule (a last.ckpt at the end if this process saved none, e.g. after
        # a resume: then one with another loop state than the uninterrupted run's): one whenever
        # last.ckpt does not hold this step.
        self._keep_last_current(trainer)

    def _keep_last_current(self, trainer: Any) -> None:
        """Write ``last.ckpt`` if no checkpoint was saved at this step (Lightning writes it after
        each top-k checkpoint, so a save at this step included it)."""
        if (
            not self.save_last
            or trainer.fast_dev_run
            or trainer.sanity_checking
            or trainer.state.fn != TrainerFn.FITTING
            or self._step_saved == trainer.global_step
        ):
            return
        metrics = {
            **trainer.callback_metrics,
            "step": torch.tensor(trainer.global_step),
            "epoch": torch.tensor(trainer.current_epoch),
        }
        filepath = self.format_checkpoint_name(metrics, self.CHECKPOINT_NAME_LAST)
        if self.last_model_path and Path(self.last_model_path).parent == Path(filepath).parent:
            filepath = self.last_model_path  # the name Lightning chose (last-v1.ckpt in a reused folder)
        self.last_model_path = filepath  # before the save: it is part of the saved state
        trainer.save_checkpoint(filepath, self.save_weights_only)

    def _release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def teardown(self, trainer: Any, pl_module: Any, stage: str) -> None:
        self._release()
        super().teardown(trainer, pl_module, stage)

    def on_exception(self, trainer: Any, pl_module: Any, exception: BaseException) -> None:
        try:
            super().on_exception(trainer, pl_module, exception)
        finally:
            self._release()

    def __del__(self) -> None:
        self._release()

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        saved_in = state_dict.get("dirpath", self.dirpath)
        if _is_local(saved_in) and saved_in != self.dirpath:
            remove_stale_temporary_checkpoints(saved_in)  # what a kill of that run left
        if saved_in == self.dirpath or state_dict.get("monitor") != self.monitor:
            super().load_state_dict(state_dict)  # same folder (Lightning restores all) or other scores
            return
        # Resumed into another folder: the scores of the checkpoints saved so far, wherever they lie.
        kept = {
            path: score
            for path, score in (state_dict.get("best_k_models") or {}).items()
            if not _is_local(path) or Path(path).is_file()
        }
        lost = sorted(set(state_dict.get("best_k_models") or {}) - set(kept))
        if lost:
            warnings.warn(
                f"resumed checkpoint selection: {len(lost)} earlier checkpoints no longer exist "
                f"(e.g. {lost[0]}); the best checkpoint is chosen among the others",
                stacklevel=2,
            )
        self.best_k_models = kept
        self.current_score = state_dict.get("current_score", self.current_score)
        if not lost:
            self.best_model_path = state_dict.get("best_model_path", self.best_model_path)
            self.best_model_score = state_dict.get("best_model_score", self.best_model_score)
            self.kth_best_model_path = state_dict.get("kth_best_model_path", self.kth_best_model_path)
            self.kth_value = state_dict.get("kth_value", self.kth_value)
        elif kept:
            worst, best = (max, min) if self.mode == "min" else (min, max)
            self.best_model_path = best(kept, key=kept.get)  # type: ignore[arg-type]
            self.best_model_score = kept[self.best_model_path]
            if self.save_top_k > 0 and len(kept) >= self.save_top_k:
                self.kth_best_model_path = worst(kept, key=kept.get)  # type: ignore[arg-type]
                self.kth_value = kept[self.kth_best_model_path]
