"""Which checkpoint ``train.py ckpt_path=...`` resumes from, and whether it may.

A resume continues the *same* training: the checkpoint must be a Lightning training checkpoint
written by this framework, with the same network configuration and the same loss as the run
that resumes it. ``ckpt_path=auto`` takes the newest ``last.ckpt`` of this task whose network and
loss match, so a U_z run never picks up a U_rho run's weights.

The rest of the run's configuration must match too, except the keys of :data:`MAY_CHANGE`
(extending ``trainer.max_steps``, logging, paths, loader and CPU options...): a resume with another
seed, learning rate, batch or image size would silently continue the old training (the restored
optimizer state even replaces the new learning rate), so it is refused, naming the keys.
A checkpoint whose weights or optimizer state hold NaN or inf is refused as well.
"""

from __future__ import annotations

import fnmatch
from pathlib import Path
from typing import Any

from m4depthu.errors import UserError
from m4depthu.model.checkpoint import CheckpointError, check_finite, load_checkpoint_file
from m4depthu.model.network import M4DepthUConfig
from m4depthu.training.run_record import flatten_config

#: Keys of the resolved run configuration (``a.b.c``, ``*`` patterns) that may differ between a run
#: and the checkpoint it resumes: what neither the training nor the checkpoint selection depends on,
#: and ``trainer.max_steps``/``max_epochs`` (extending a run; a schedule's ``total_steps`` that follows
#: ``trainer.max_steps`` follows it). Everything else must be as the checkpoint's run had it.
MAY_CHANGE: tuple[str, ...] = (
    "ckpt_path",
    "task_name",
    "tags",
    "paths.*",
    "logger",
    "logger.*",
    "extras.*",
    "trainer.max_steps",
    "trainer.max_epochs",
    "trainer.val_check_interval",
    "trainer.check_val_every_n_epoch",
    "trainer.log_every_n_steps",
    "trainer.enable_progress_bar",
    "trainer.enable_model_summary",
    "trainer.default_root_dir",
    "trainer.num_sanity_val_steps",
    "trainer.limit_test_batches",
    "trainer.profiler",
    "data.num_workers",
    "data.pin_memory",
    "data.persistent_workers",
    "data.frame_cache_mb",
    "cpu_threads",
    "keep_freed_memory",
    "test",
    "test_baselines",
    "constant_baseline",
    "calibrate",
    "calibration.*",
    "model.picture_every_n_steps",
    "callbacks.*",
    "callbacks.model_checkpoint.dirpath",
    # Where the data lies (resolved paths: a moved cache or dataset root, a relative or absolute path).
    "data.root",
    "data.val_root",
    "data.train_split",
    "data.val_split",
    "data.test_split",
)
#: Keys under a ``MAY_CHANGE`` pattern that must still match (the checkpoint selection).
MUST_MATCH: tuple[str, ...] = ("callbacks.model_checkpoint.*",)
#: :data:`MAY_CHANGE` in words, for the error message.
MAY_CHANGE_SUMMARY = (
    "trainer.max_steps/max_epochs, the validation and logging cadence, logger, paths, "
    "callbacks other than model_checkpoint, the data's location, data.num_workers and the other loader, "
    "CPU and test options"
)


class ResumeError(UserError, ValueError):
    """The checkpoint given to ``train.py ckpt_path=`` cannot be resumed by this run."""


def read_training_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint at ``path`` (memory-mapped), checked to be a Lightning training checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise ResumeError(f"ckpt_path={path} does not exist")
    try:
        checkpoint = load_checkpoint_file(path, mmap=True)
    except CheckpointError as error:
        raise ResumeError(f"ckpt_path={path}: {error}") from error
    if not isinstance(checkpoint, dict) or "m4depthu" not in checkpoint:
        raise ResumeError(
            f"ckpt_path={path} is not an m4depthu checkpoint; train.py resumes from the checkpoints/last.ckpt it writes"
        )
    if "pytorch-lightning_version" not in checkpoint or "optimizer_states" not in checkpoint:
        raise ResumeError(
            f"ckpt_path={path} holds a network only (no optimizer or loop state), e.g. an exported or converted "
            "model: it can be evaluated (eval.py) or used for prediction, not resumed"
        )
    return checkpoint


def check_resumable_values(checkpoint: dict[str, Any], path: str | Path) -> None:
    """Refuse a training checkpoint whose weights or optimizer state hold NaN or inf.

    Raises:
        ResumeError: naming the file and the first non-finite tensor.
    """
    try:
        check_finite(checkpoint, path, sections=("state_dict", "optimizer_states"))
    except CheckpointError as error:
        raise ResumeError(f"ckpt_path={path}: {error}") from error


def _may_change(key: str) -> bool:
    if key in MAY_CHANGE:
        return True
    if any(fnmatch.fnmatchcase(key, pattern) for pattern in MUST_MATCH):
        return False
    return any(fnmatch.fnmatchcase(key, pattern) for pattern in MAY_CHANGE)


def _follows_max_steps(flat: dict[str, Any]) -> bool:
    """A schedule's ``total_steps`` is ``trainer.max_steps`` (conf/model/scheduler/warmup_cosine.yaml)."""
    return "model.scheduler.total_steps" in flat and flat["model.scheduler.total_steps"] == flat.get(
        "trainer.max_steps"
    )


def config_changes(stored: dict[str, Any] | None, current: dict[str, Any] | None) -> list[tuple[str, Any, Any]]:
    """``(key, checkpoint's value, this run's value)`` of each configuration key that differs and
    may not change on resume (:data:`MAY_CHANGE`), sorted. Only keys present in both are compared
    (a key only one has comes from another version of the configuration); no stored configuration
    (a checkpoint written by hand) compares as equal."""
    if not stored or not current:
        return []
    old, new = flatten_config(stored), flatten_config(current)
    if _follows_max_steps(old) and _follows_max_steps(new):  # extending the run stretches the schedule
        del old["model.scheduler.total_steps"], new["model.scheduler.total_steps"]
    return [
        (key, old[key], new[key])
        for key in sorted(set(old) & set(new), key=lambda k: (k.count("."), k))
        if old[key] != new[key] and not _may_change(key)
    ]


def config_mismatch(checkpoint: dict[str, Any], run_config: dict[str, Any] | None) -> str | None:
    """What of ``run_config`` differs from the configuration ``checkpoint`` was trained with, as
    ``"was trained with seed=42; this run has seed=7"`` (None: nothing that matters)."""
    changes = config_changes(checkpoint.get("m4depthu", {}).get("run_config"), run_config)
    if not changes:
        return None
    shown, more = changes[:6], len(changes) - 6
    rest = f" (and {more} more)" if more > 0 else ""
    old = ", ".join(f"{key}={value}" for key, value, _ in shown)
    new = ", ".join(f"{key}={value}" for key, _, value in shown)
    return f"was trained with {old}{rest}; this run has {new}"


def _refusal(ckpt_path: str, path: str | Path, why: str) -> ResumeError:
    return ResumeError(
        f"ckpt_path={ckpt_path}: the checkpoint at {path} {why}; only {MAY_CHANGE_SUMMARY} "
        "may change on resume (docs/training.md, Resuming); start a new run with ckpt_path=null"
    )


def _loss_of(run_config: dict[str, Any] | None) -> dict[str, Any] | None:
    return None if not run_config else run_config.get("loss")


def with_network_defaults(stored: dict[str, Any] | None) -> dict[str, Any] | None:
    """A stored network configuration with the keys it predates filled in with their defaults: a
    checkpoint written before a key of ``M4DepthUConfig`` existed was built as that key's default
    builds (each new key defaults to the behaviour before it)."""
    if stored is None:
        return None
    return {**M4DepthUConfig().to_dict(), **stored}


def resume_mismatch(
    checkpoint: dict[str, Any], network_config: dict[str, Any], loss_config: dict[str, Any] | None
) -> str | None:
    """Why this run cannot resume ``checkpoint`` (None if it can)."""
    meta = checkpoint.get("m4depthu", {})
    stored_net = with_network_defaults(meta.get("network_config"))
    if stored_net != network_config:
        keys = sorted(
            k for k in set(stored_net or {}) | set(network_config) if (stored_net or {}).get(k) != network_config.get(k)
        )
        differences = ", ".join(
            f"{k}: checkpoint {(stored_net or {}).get(k)!r} vs run {network_config.get(k)!r}" for k in keys
        )
        return f"its network configuration differs ({differences})"
    stored_loss = _loss_of(meta.get("run_config"))
    if loss_config is not None and stored_loss is not None and stored_loss != loss_config:
        keys = sorted(k for k in set(stored_loss) | set(loss_config) if stored_loss.get(k) != loss_config.get(k))
        differences = ", ".join(f"{k}: checkpoint {stored_loss.get(k)!r} vs run {loss_config.get(k)!r}" for k in keys)
        return f"its loss differs ({differences})"
    return None


def resolve_ckpt_path(
    ckpt_path: str | None,
    log_dir: str | Path,
    task_name: str,
    network_config: dict[str, Any] | None = None,
    loss_config: dict[str, Any] | None = None,
    run_config: dict[str, Any] | None = None,
) -> str | None:
    """The checkpoint to resume, or None to start from scratch.

    Args:
        ckpt_path: a file, ``"auto"`` (the newest matching ``last.ckpt`` under
            ``log_dir/task_name``, None if there is none) or None.
        network_config, loss_config: this run's; a checkpoint that differs is refused (a file) or
            passed over (``auto``). None skips that check.
        run_config: this run's resolved configuration; a checkpoint trained with other values of
            keys outside :data:`MAY_CHANGE` is passed over by ``auto`` for a newer one that matches
            and otherwise refused. None skips that check.

    Raises:
        ResumeError: the file does not exist, is not a training checkpoint, does not match, or
            holds non-finite weights or optimizer state.
    """
    if ckpt_path in (None, "", "null"):
        return None
    if ckpt_path != "auto":
        checkpoint = read_training_checkpoint(ckpt_path)
        if network_config is not None and (why := resume_mismatch(checkpoint, network_config, loss_config)):
            raise ResumeError(f"ckpt_path={ckpt_path} cannot be resumed by this run: {why}")
        if why := config_mismatch(checkpoint, run_config):
            raise _refusal(ckpt_path, ckpt_path, why)
        check_resumable_values(checkpoint, ckpt_path)
        return str(ckpt_path)
    candidates = sorted(
        Path(log_dir, task_name).glob("**/checkpoints/last.ckpt"), key=lambda p: p.stat().st_mtime, reverse=True
    )
    refused: tuple[Path, str] | None = None  # the newest of this network and loss, trained otherwise
    for candidate in candidates:
        try:
            checkpoint = read_training_checkpoint(candidate)
        except ResumeError:
            continue
        if network_config is not None and resume_mismatch(checkpoint, network_config, loss_config) is not None:
            continue
        if why := config_mismatch(checkpoint, run_config):
            refused = refused or (candidate, why)
            continue
        check_resumable_values(checkpoint, candidate)
        return str(candidate)
    if refused is not None:
        raise _refusal(ckpt_path, *refused)
    return None
