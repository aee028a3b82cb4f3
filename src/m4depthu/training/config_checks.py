"""The values train.py and eval.py check before anything is created (run files, loggers).

A value that would fail later (deep inside a training step, a DataLoader, Lightning's loop) or
silently train nothing is refused here in one line naming the key: ``data.image_size`` must be
two positive multiples of the coarsest level's stride 2^levels, ``data.seq_len`` at least 2 (the
loss skips frame 0, which only initialises the recurrence), ``data.batch_size`` at least 1,
``data.num_workers`` at least 0, ``loss.beta`` and ``loss.uncertainty_weight`` at least 0,
``trainer.max_steps`` -1 (no step limit) or at least 1.
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from m4depthu.errors import UserError


class ConfigError(UserError, ValueError):
    """A configuration value that cannot work."""


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_image_size(key: str, value: Any, multiple: int | None = None, why: str = "") -> None:
    """``value`` is null or ``[H, W]`` of positive integers, multiples of ``multiple`` if given."""
    if value is None:
        return
    size = list(value) if not isinstance(value, (str, bytes)) and hasattr(value, "__iter__") else None
    if size is None or len(size) != 2 or not all(_is_int(v) and v > 0 for v in size):
        raise ConfigError(f"{key}={_shown(value)}: expected [height, width], two positive integers")
    if multiple and (size[0] % multiple or size[1] % multiple):
        fit = [max(multiple, round(v / multiple) * multiple) for v in size]
        raise ConfigError(
            f"{key}={size} is not a multiple of 2^levels = {multiple} in both dimensions{why}: "
            f"e.g. {key}=[{fit[0]},{fit[1]}]"
        )


def _shown(value: Any) -> str:
    try:
        return str(list(value)) if not isinstance(value, str) else repr(value)
    except TypeError:
        return repr(value)


def check_data_options(data_cfg: DictConfig | dict, multiple: int | None = None, why: str = "") -> None:
    """``data.image_size``, ``data.val_image_size`` and ``data.num_workers`` (train.py and eval.py)."""
    check_image_size("data.image_size", data_cfg.get("image_size"), multiple, why)
    check_image_size("data.val_image_size", data_cfg.get("val_image_size"), multiple, why)
    workers = data_cfg.get("num_workers", 0)
    if not _is_int(workers) or workers < 0:
        raise ConfigError(f"data.num_workers={workers!r}: expected an integer >= 0 (0 = load in the main process)")


def check_dataset_kinds(data_cfg: DictConfig | dict) -> None:
    """``data.kind`` and ``data.val_kind`` name registered frame sources, once ``data.source_module``
    (a user's module that registers its own source) is imported."""
    from m4depthu.data.registry import SourceModuleError, UnknownDatasetKind, get_source, import_source_module

    try:
        import_source_module(data_cfg.get("source_module"))
    except SourceModuleError as error:
        raise ConfigError(str(error)) from None
    for key in ("kind", "val_kind"):
        kind = data_cfg.get(key)
        if kind is None:
            continue
        try:
            get_source(str(kind))
        except UnknownDatasetKind as error:
            raise ConfigError(f"data.{key}={kind!r}: {error}") from None


def check_training_config(cfg: DictConfig) -> None:
    """Refuse a train.py configuration that cannot work (module docstring), in one line naming the key."""
    check_dataset_kinds(cfg.data)
    levels = cfg.model.net.get("levels", 6)
    multiple = 2 ** int(levels) if _is_int(levels) and levels > 0 else None
    check_data_options(cfg.data, multiple, f" (model.net.levels={levels})")
    data = cfg.data
    batch = data.get("batch_size")
    if not _is_int(batch) or batch < 1:
        raise ConfigError(f"data.batch_size={batch!r}: expected an integer >= 1")
    seq_len, db_seq_len = data.get("seq_len"), data.get("db_seq_len")
    if not _is_int(seq_len) or seq_len < 2:
        raise ConfigError(
            f"data.seq_len={seq_len!r}: expected an integer >= 2 (the loss skips frame 0 of every "
            f"window, which only initialises the recurrence)"
        )
    if _is_int(db_seq_len) and seq_len > db_seq_len:
        raise ConfigError(
            f"data.seq_len={seq_len} is longer than data.db_seq_len={db_seq_len}, the chunk a window is drawn from"
        )
    for key in ("beta", "uncertainty_weight"):
        value = cfg.loss.get(key)
        if value is not None and (not _is_number(value) or value < 0):
            raise ConfigError(f"loss.{key}={value!r}: expected a number >= 0")
    max_steps = cfg.trainer.get("max_steps", -1)
    if max_steps is not None and (not _is_int(max_steps) or (max_steps != -1 and max_steps < 1)):
        raise ConfigError(
            f"trainer.max_steps={max_steps!r}: expected an integer >= 1, or -1 (no step limit: "
            f"trainer.max_epochs ends the run)"
        )
