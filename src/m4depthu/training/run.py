"""``train(cfg)``: what ``python train.py`` does, callable from tests with a composed config."""

from __future__ import annotations

import copy
from dataclasses import dataclass
import re
from pathlib import Path
from typing import Any

import hydra
import lightning as L
from omegaconf import DictConfig, OmegaConf

import m4depthu.config_resolvers  # noqa: F401 - resolvers of conf/hydra
from m4depthu.loggers import configure_wandb_mode, finish_loggers, hparam_metric_names, hparam_metrics, instantiate_list
from m4depthu.cpu_threads import configure_cpu_threads, parse_cpu_threads, threads_for_device
from m4depthu.training.cpu_threads_callback import ThreadGovernorCallback
from m4depthu.training.checkpoint_io import AtomicCheckpointIO
from m4depthu.training.extras import apply_extras
from m4depthu.training.global_batch import apply_global_batch, startup_lines
from m4depthu.training.host_memory import keep_freed_memory
from m4depthu.training.quiet import quiet_lightning
from m4depthu.training.resume import resolve_ckpt_path
from m4depthu.training.module import TrainingDiverged
from m4depthu.training.trainer_options import check_trainer_options, honour_display_switches, lightning_trainer_config, module_options
from m4depthu.training.config_checks import check_training_config
from m4depthu.training.run_record_callback import RunRecordCallback
from m4depthu.result_files import write_json, write_text as write_text_atomic
from m4depthu.metrics.tables import markdown_table, plain_metrics, print_table


def offline_by_default(cfg: DictConfig | None = None) -> None:
    """No call may need the internet: wandb stays offline unless the user says otherwise
    (``logger.wandb.offline=false`` or ``WANDB_MODE``: m4depthu.loggers.configure_wandb_mode)."""
    configure_wandb_mode(cfg.get("logger") if cfg is not None else None)


def build_module(cfg: DictConfig, run_config: dict | None = None):
    """The LightningModule of ``cfg`` (network, loss, partial optimizer), with the ``trainer.*``
    options it applies itself (gradient clipping, accumulation: training/trainer_options.py)."""
    loss = hydra.utils.instantiate(cfg.loss)
    module = hydra.utils.instantiate(cfg.model, loss=loss, **module_options(cfg.trainer),
                                     global_batch_size=cfg.data.get("global_batch_size"))
    module.run_config = run_config  # not through instantiate: it would build the _target_s inside
    return module


def _trains_on_cpu(cfg: DictConfig) -> bool:
    """Whether the Trainer of ``cfg`` will run on the CPU (accelerator cpu, or auto without CUDA)."""
    accelerator = str(cfg.trainer.get("accelerator", "auto"))
    if accelerator == "auto":
        import torch

        return not torch.cuda.is_available()
    return accelerator == "cpu"


def cpu_threads_callbacks(cfg: DictConfig) -> list[Any]:
    """``cpu_threads``: auto → a ThreadGovernorCallback for CPU training; N → fixed now; torch → nothing."""
    option = cfg.get("cpu_threads", "auto")
    if not _trains_on_cpu(cfg):
        threads_for_device(option, "cuda")  # a fixed count still applies to the host threads
        return []
    if option == "auto":
        return [ThreadGovernorCallback()]
    configure_cpu_threads(option)
    return []


def build_trainer(cfg: DictConfig, callbacks: list[Any], loggers: list[Any]) -> L.Trainer:
    """The Trainer of ``cfg.trainer``, saving checkpoints atomically unless plugins are configured
    (less the options the module applies: training/trainer_options.py)."""
    plugins = None if cfg.trainer.get("plugins") else [AtomicCheckpointIO()]
    extra = {"plugins": plugins} if plugins else {}
    return hydra.utils.instantiate(lightning_trainer_config(cfg.trainer), callbacks=callbacks, logger=loggers or False, **extra)


def checkpoints_written(folder: Path) -> str:
    """Which checkpoints ``folder`` holds, for the message of a diverged run."""
    names = sorted(p.name for p in folder.glob("*.ckpt") if not p.name.startswith(".")) if folder.is_dir() else []
    if not names:
        return "no checkpoint was written"
    return f"checkpoints written before it: {', '.join(names)} in {folder}"


def best_label(path: str) -> str:
    """``"best checkpoint: step 300"`` from a checkpoint file name (``step0000300-ause...``)."""
    match = re.search(r"step(\d+)", Path(path).name) if path else None
    return f"best checkpoint: step {int(match.group(1))}" if match else "final weights"


@dataclass(frozen=True)
class TrainingResult:
    """What a run produced: the test metrics (empty without ``cfg.test``), the best value of the
    monitored validation metric (``callbacks.model_checkpoint.monitor``; None if never validated)
    and the checkpoint that holds it."""

    test_metrics: dict[str, float]
    best_score: float | None
    best_checkpoint: str | None


def train(cfg: DictConfig) -> dict[str, float]:
    """Fit, then (``cfg.test``) evaluate the best checkpoint; returns the test metrics."""
    return fit_and_test(cfg).test_metrics


def fit_and_test(cfg: DictConfig) -> TrainingResult:
    """What ``python train.py`` does (see :func:`train`); the result carries the monitored
    validation metric, which train.py returns to Hydra so that a sweeper can optimise it."""
    apply_extras(cfg)  # extras.enforce_tags may refuse the run: before anything is created
    parse_cpu_threads(cfg.get("cpu_threads", "auto"))  # likewise a bad cpu_threads
    # The per-device batch of data.global_batch_size, written into cfg before the run's config is
    # taken (training/global_batch.py); Trainer options that cannot work are refused.
    batch = apply_global_batch(cfg)
    check_trainer_options(cfg.trainer, batch.devices)
    check_training_config(cfg)  # values that would fail later (inside a step, a loader) or train nothing
    offline_by_default(cfg)
    quiet_lightning()
    if cfg.get("keep_freed_memory", True) and _trains_on_cpu(cfg):
        keep_freed_memory()  # measured to help CPU training only (docs/performance.md)
    L.seed_everything(cfg.seed, workers=True)
    output_dir = Path(cfg.paths.output_dir)
    run_config = OmegaConf.to_container(cfg, resolve=True)
    datamodule = hydra.utils.instantiate(cfg.data)
    module = build_module(cfg, run_config)
    # Everything the user gave is checked before anything is created (loggers, run files).
    ckpt_path = resolve_ckpt_path(cfg.get("ckpt_path"), cfg.paths.log_dir, cfg.task_name,
                                  module.net.config.to_dict(), run_config.get("loss"), run_config)
    datamodule.check(test=bool(cfg.get("test")))
    callbacks = honour_display_switches(cfg.trainer, instantiate_list(cfg.get("callbacks")))
    callbacks += cpu_threads_callbacks(cfg)
    # What ran, to every logger, the checkpoints and run_record.json (training/run_record.py).
    monitor = OmegaConf.select(cfg, "callbacks.model_checkpoint.monitor")
    record_callback = RunRecordCallback(run_config, output_dir, hparam_metric_names(bool(cfg.get("test")), monitor))
    callbacks.append(record_callback)
    loggers = instantiate_list(cfg.get("logger"))
    trainer = build_trainer(cfg, callbacks, loggers)
    if trainer.world_size != batch.devices:
        raise RuntimeError(f"the Trainer runs {trainer.world_size} processes, the global batch assumed {batch.devices}")
    # The seed's initial weights, for the untrained row of the test table (test_baselines).
    initial_weights = copy.deepcopy(module.net.state_dict()) if cfg.get("test_baselines") else None
    if trainer.global_rank == 0:
        print("\n".join(startup_lines(batch, cfg)))
        write_text_atomic(output_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    try:
        trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
    except TrainingDiverged as error:
        saver = trainer.checkpoint_callback
        folder = Path(saver.dirpath) if saver is not None and getattr(saver, "dirpath", None) else output_dir / "checkpoints"
        raise TrainingDiverged(f"{error}; {checkpoints_written(folder)}") from error

    metrics: dict[str, float] = {}
    if cfg.get("test"):
        best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
        results = trainer.test(module, datamodule=datamodule, ckpt_path=best or None, verbose=False)
        metrics = plain_metrics(results[0] if results else {}, prefix="test/")
        label = f"{cfg.task_name} ({cfg.loss.uncertainty_mode})"
        table = {f"{label}, {best_label(best)}": metrics}
        if cfg.get("test_baselines"):
            module.net.load_state_dict(initial_weights)
            results = trainer.test(module, datamodule=datamodule, verbose=False)
            table[f"untrained network (seed {cfg.seed})"] = plain_metrics(results[0] if results else {}, prefix="test/")
        if trainer.global_rank == 0:
            print_table(table, title=f"Test metrics on {cfg.data.get('test_split')}")
            write_json(output_dir / "test_metrics.json", metrics)
            if cfg.get("test_baselines"):
                write_json(output_dir / "test_baselines.json", table)
            write_text_atomic(output_dir / "test_metrics.md", markdown_table(table))
    if trainer.global_rank == 0:
        print(f"checkpoints: {output_dir / 'checkpoints'}")
        if best_path := (trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""):
            print(f"best checkpoint: {best_path}")
        print(f"logs and config: {output_dir}")
    callback = trainer.checkpoint_callback
    score = getattr(callback, "best_model_score", None) if callback else None
    best_score = float(score) if score is not None else None
    # The hparam metrics' values (TensorBoard's HPARAMS tab), where the loggers got the record: not
    # in the parent of ddp_spawn's processes, whose loggers would open new folders.
    if trainer.global_rank == 0 and record_callback.delivered and trainer.loggers:
        finish_loggers(trainer.loggers, hparam_metrics(metrics, best_score, monitor), trainer.global_step)
    return TrainingResult(metrics, best_score, (callback.best_model_path or None) if callback else None)
