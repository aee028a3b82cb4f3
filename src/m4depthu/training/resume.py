"""Which checkpoint ``train.py ckpt_path=...`` resumes from, and whether it may.

A resume continues the *same* training: the checkpoint must be a Lightning training checkpoint
written by this framework, with the same network configuration and the same loss as the run
that resumes it. ``ckpt_path=auto`` takes the newest ``last.ckpt`` of this task whose network and
loss match, so a U_z run never picks up a U_rho run's weights.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from m4depthu.errors import UserError


class ResumeError(UserError, ValueError):
    """The checkpoint given to ``train.py ckpt_path=`` cannot be resumed by this run."""


def read_training_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint at ``path`` (memory-mapped), checked to be a Lightning training checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise ResumeError(f"ckpt_path={path} does not exist")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception as error:  # noqa: BLE001 - any unreadable file, with its name
        raise ResumeError(f"ckpt_path={path}: cannot read it as a checkpoint ({' '.join(str(error).split())[:200]})") from error
    if not isinstance(checkpoint, dict) or "m4depthu" not in checkpoint:
        raise ResumeError(f"ckpt_path={path} is not an m4depthu checkpoint; train.py resumes from the checkpoints/last.ckpt it writes")
    if "pytorch-lightning_version" not in checkpoint or "optimizer_states" not in checkpoint:
        raise ResumeError(
            f"ckpt_path={path} holds a network only (no optimizer or loop state), e.g. an exported or converted "
            "model: it can be evaluated (eval.py) or used for prediction, not resumed"
        )
    return checkpoint


def _loss_of(run_config: dict[str, Any] | None) -> dict[str, Any] | None:
    return None if not run_config else run_config.get("loss")


def resume_mismatch(checkpoint: dict[str, Any], network_config: dict[str, Any], loss_config: dict[str, Any] | None) -> str | None:
    """Why this run cannot resume ``checkpoint`` (None if it can)."""
    meta = checkpoint.get("m4depthu", {})
    stored_net = meta.get("network_config")
    if stored_net != network_config:
        keys = sorted(k for k in set(stored_net or {}) | set(network_config) if (stored_net or {}).get(k) != network_config.get(k))
        differences = ", ".join(f"{k}: checkpoint {(stored_net or {}).get(k)!r} vs run {network_config.get(k)!r}" for k in keys)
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
) -> str | None:
    """The checkpoint to resume, or None to start from scratch.

    Args:
        ckpt_path: a file, ``"auto"`` (the newest matching ``last.ckpt`` under
            ``log_dir/task_name``, None if there is none) or None.
        network_config, loss_config: this run's; a checkpoint that differs is refused (a file) or
            passed over (``auto``). None skips that check.

    Raises:
        ResumeError: the file does not exist, is not a training checkpoint, or does not match.
    """
    if ckpt_path in (None, "", "null"):
        return None
    if ckpt_path != "auto":
        checkpoint = read_training_checkpoint(ckpt_path)
        if network_config is not None and (why := resume_mismatch(checkpoint, network_config, loss_config)):
            raise ResumeError(f"ckpt_path={ckpt_path} cannot be resumed by this run: {why}")
        return str(ckpt_path)
    candidates = sorted(Path(log_dir, task_name).glob("**/checkpoints/last.ckpt"), key=lambda p: p.stat().st_mtime, reverse=True)
    for candidate in candidates:
        try:
            checkpoint = read_training_checkpoint(candidate)
        except ResumeError:
            continue
        if network_config is None or resume_mismatch(checkpoint, network_config, loss_config) is None:
            return str(candidate)
    return None
