"""The ``trainer.*`` options the LightningModule applies itself, and those that cannot work with it.

The module optimises manually (``automatic_optimization = False``) so that a non-finite step is
skipped on every DDP rank, and Lightning refuses its own gradient clipping and accumulation then.
The user still types them as in any Lightning project (``trainer.gradient_clip_val=1.0``,
``trainer.gradient_clip_algorithm=value``, ``trainer.accumulate_grad_batches=2``): they are taken
out of the Trainer's arguments and given to the module (:func:`module_options`), and the Trainer's
batch-counted cadences (``val_check_interval`` and ``log_every_n_steps`` as integers) are
multiplied by the accumulation, so that they keep counting optimizer steps as ``max_steps`` does.
"""

from __future__ import annotations

import inspect
from typing import Any

from omegaconf import DictConfig, OmegaConf

from m4depthu.errors import UserError

#: Trainer options the module applies (Lightning's own implementation needs automatic optimization).
MODULE_OPTIONS = ("gradient_clip_val", "gradient_clip_algorithm", "accumulate_grad_batches")

#: Trainer options this project cannot honour, with the reason.
REFUSED = {
    "barebones": "the module logs its losses and metrics (self.log), which Lightning forbids in barebones mode",
}

#: Integer Trainer options counted in training batches that this project counts in optimizer steps.
STEP_CADENCES = ("val_check_interval", "log_every_n_steps")

_TRAINER_TARGETS = ("lightning.Trainer", "lightning.pytorch.Trainer", "pytorch_lightning.Trainer")


class TrainerOptionError(UserError, ValueError):
    """A ``trainer.*`` option that cannot work with this project, or a bad value of one it applies."""


def _trainer_arguments() -> set[str]:
    import lightning as L

    return set(inspect.signature(L.Trainer.__init__).parameters) - {"self"}


def check_trainer_options(trainer_cfg: DictConfig, world_size: int = 1) -> None:
    """Refuse, in one line naming the key, a ``trainer.*`` option that would fail or silently do something else.

    Args:
        trainer_cfg: ``cfg.trainer``.
        world_size: processes the run trains with (``use_distributed_sampler`` must be off beyond 1).
    """
    if str(trainer_cfg.get("_target_", "")) in _TRAINER_TARGETS:
        known = _trainer_arguments()
        for key in trainer_cfg:
            if key != "_target_" and key not in known:
                raise TrainerOptionError(f"trainer.{key} is not an argument of lightning.Trainer")
    for key, reason in REFUSED.items():
        if value := trainer_cfg.get(key):
            shown = str(value).lower() if isinstance(value, bool) else value
            raise TrainerOptionError(f"trainer.{key}={shown} cannot work here: {reason}")
    if world_size > 1 and trainer_cfg.get("use_distributed_sampler", True):
        raise TrainerOptionError(
            f"trainer.use_distributed_sampler=true with {world_size} processes would shard the data twice: the data "
            f"module shards training windows and evaluation trajectories itself (leave it false, as trainer=ddp does)"
        )
    module_options(trainer_cfg)  # the values the module takes over


def module_options(trainer_cfg: DictConfig | dict) -> dict[str, Any]:
    """``gradient_clip_val``, ``gradient_clip_algorithm`` and ``accumulate_grad_batches`` of ``trainer_cfg``,
    checked, as keyword arguments of :class:`~m4depthu.training.module.M4DepthULitModule`."""
    clip = trainer_cfg.get("gradient_clip_val")
    algorithm = trainer_cfg.get("gradient_clip_algorithm")
    accumulate = trainer_cfg.get("accumulate_grad_batches", 1)
    if clip is not None and (isinstance(clip, bool) or not isinstance(clip, (int, float)) or clip < 0):
        raise TrainerOptionError(
            f"trainer.gradient_clip_val={clip!r}: expected a number >= 0 (0 or null = no clipping)"
        )
    if algorithm is not None and str(algorithm).lower() not in ("norm", "value"):
        raise TrainerOptionError(f"trainer.gradient_clip_algorithm={algorithm!r}: expected norm or value")
    if accumulate is None:
        accumulate = 1
    if isinstance(accumulate, bool) or not isinstance(accumulate, int) or accumulate < 1:
        raise TrainerOptionError(
            f"trainer.accumulate_grad_batches={accumulate!r}: expected an integer >= 1 "
            f"(a schedule of accumulations is not supported)"
        )
    return {
        "gradient_clip_val": float(clip) if clip else None,
        "gradient_clip_algorithm": None if algorithm is None else str(algorithm).lower(),
        "accumulate_grad_batches": int(accumulate),
    }


def lightning_trainer_config(trainer_cfg: DictConfig) -> DictConfig:
    """``trainer_cfg`` as the Trainer takes it: without the options the module applies, with the
    integer batch cadences (``val_check_interval``, ``log_every_n_steps``) counted in optimizer steps."""
    accumulate = module_options(trainer_cfg)["accumulate_grad_batches"]
    config = OmegaConf.to_container(trainer_cfg, resolve=True)
    for key in MODULE_OPTIONS:
        config.pop(key, None)
    if accumulate > 1:
        for key in STEP_CADENCES:
            value = config.get(key)
            if isinstance(value, int) and not isinstance(value, bool):
                config[key] = value * accumulate
    return OmegaConf.create(config)


def honour_display_switches(trainer_cfg: DictConfig, callbacks: list[Any]) -> list[Any]:
    """``callbacks`` without the progress bar when ``trainer.enable_progress_bar=false``, the model
    summary when ``trainer.enable_model_summary=false`` and the checkpoint callback when
    ``trainer.enable_checkpointing=false``: each switch takes effect (Lightning refuses a progress-bar
    or checkpoint callback with its switch off, and prints a summary callback's table whatever the
    switch says)."""
    from lightning.pytorch.callbacks import Checkpoint, ModelSummary, ProgressBar

    switches = {
        "enable_progress_bar": ProgressBar,
        "enable_model_summary": ModelSummary,
        "enable_checkpointing": Checkpoint,
    }
    dropped = tuple(kind for key, kind in switches.items() if trainer_cfg.get(key, True) is False)
    return [callback for callback in callbacks if not (dropped and isinstance(callback, dropped))]
