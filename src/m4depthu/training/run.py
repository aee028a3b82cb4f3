"""``train(cfg)``: what ``python train.py`` does, callable from tests with a composed config."""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hydra
import lightning as L
from hydra.errors import InstantiationException
from omegaconf import DictConfig, OmegaConf

import m4depthu.config_resolvers  # noqa: F401 - resolvers of conf/hydra
from m4depthu.cpu_threads import DEFAULT_CPU_THREADS, configure_cpu_threads, parse_cpu_threads, threads_for_device
from m4depthu.errors import UserError
from m4depthu.evaluation.constant_baseline import constant_depth_baseline, constant_label, stream_depths
from m4depthu.evaluation.protocol import EvaluationRules
from m4depthu.loggers import configure_wandb_mode, finish_loggers, hparam_metric_names, hparam_metrics, instantiate_list
from m4depthu.metrics.tables import markdown_table, plain_metrics, print_table
from m4depthu.result_files import write_json
from m4depthu.result_files import write_text as write_text_atomic
from m4depthu.training.calibrate_best import calibrate_best_checkpoint
from m4depthu.training.checkpoint_io import AtomicCheckpointIO
from m4depthu.training.config_checks import check_training_config
from m4depthu.training.cpu_threads_callback import ThreadGovernorCallback
from m4depthu.training.extras import apply_extras
from m4depthu.training.global_batch import GlobalBatch, apply_global_batch, startup_lines
from m4depthu.training.host_memory import keep_freed_memory
from m4depthu.training.module import TrainingDiverged
from m4depthu.training.quiet import quiet_lightning
from m4depthu.training.resume import resolve_ckpt_path
from m4depthu.training.run_record_callback import RunRecordCallback
from m4depthu.training.schedule_notice import hydra_choices, schedule_notice
from m4depthu.training.trainer_options import (
    check_trainer_options,
    honour_display_switches,
    lightning_trainer_config,
    module_options,
)


def offline_by_default(cfg: DictConfig | None = None) -> None:
    """No call may need the internet: wandb stays offline unless the user says otherwise
    (``logger.wandb.offline=false`` or ``WANDB_MODE``: m4depthu.loggers.configure_wandb_mode)."""
    configure_wandb_mode(cfg.get("logger") if cfg is not None else None)


def instantiate_reporting_user_errors(node: Any, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate``, but a problem with what the user gave (a :class:`UserError` raised
    inside a ``_target_``: a bad ``model.init_weights``, a data key the kind does not take) comes out
    as itself, not wrapped in Hydra's InstantiationException, so that train.py prints its one line."""
    try:
        return hydra.utils.instantiate(node, **kwargs)
    except InstantiationException as error:
        cause = error.__cause__
        while isinstance(cause, InstantiationException):
            cause = cause.__cause__
        if isinstance(cause, UserError):
            raise cause from None
        raise


def build_module(cfg: DictConfig, run_config: dict | None = None):
    """The LightningModule of ``cfg`` (network, loss, partial optimizer), with the ``trainer.*``
    options it applies itself (gradient clipping, accumulation: training/trainer_options.py)."""
    loss = hydra.utils.instantiate(cfg.loss)
    module = instantiate_reporting_user_errors(
        cfg.model, loss=loss, **module_options(cfg.trainer), global_batch_size=cfg.data.get("global_batch_size")
    )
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
    option = cfg.get("cpu_threads", DEFAULT_CPU_THREADS)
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
    return hydra.utils.instantiate(
        lightning_trainer_config(cfg.trainer), callbacks=callbacks, logger=loggers or False, **extra
    )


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


@dataclass
class TrainingRun:
    """Everything one run builds before fitting (:func:`build_run`), shared by the later steps."""

    cfg: DictConfig
    output_dir: Path
    datamodule: Any
    module: Any
    trainer: L.Trainer
    ckpt_path: str | None  # the checkpoint to resume from (None: a fresh run)
    record_callback: RunRecordCallback
    monitor: str | None  # callbacks.model_checkpoint.monitor
    initial_weights: dict | None  # the seed's initial weights (test_baselines), else None

    @property
    def is_main(self) -> bool:
        """Whether this process writes the run's files and prints (global rank 0)."""
        return self.trainer.global_rank == 0

    @property
    def best_checkpoint(self) -> str:
        """Path of the best checkpoint by the monitored metric ("" when none was saved)."""
        return self.trainer.checkpoint_callback.best_model_path if self.trainer.checkpoint_callback else ""


@dataclass(frozen=True)
class CheckpointTestResults:
    """The test step's output: the tested checkpoint's metrics and the table printed and written
    (its row, then the untrained baseline's with ``test_baselines``), both keyed ``test/...``."""

    metrics: dict[str, float]
    table: dict[str, dict[str, float]]


def fit_and_test(cfg: DictConfig) -> TrainingResult:
    """What ``python train.py`` does (see :func:`train`); the result carries the monitored
    validation metric, which train.py returns to Hydra so that a sweeper can optimise it.

    Steps: check the config, prepare the process, build the run (data, module, callbacks,
    loggers, Trainer), fit, test (best checkpoint and baselines), write and report the results."""
    batch = check_config(cfg)
    prepare_process(cfg)
    run = build_run(cfg, batch)
    if run.is_main:
        record_start(run, batch)
    fit(run)
    results = evaluate_test_split(run) if cfg.get("test") else CheckpointTestResults({}, {})
    if run.is_main and cfg.get("test"):
        write_test_results(run, results)
    return finish(run, results.metrics)


def check_config(cfg: DictConfig) -> GlobalBatch:
    """Refuse what would fail later, before anything is created; returns the global batch split.

    Writes the per-device batch of ``data.global_batch_size`` into ``cfg`` before the run's
    config is taken (training/global_batch.py)."""
    apply_extras(cfg)  # extras.enforce_tags may refuse the run: before anything is created
    parse_cpu_threads(cfg.get("cpu_threads", DEFAULT_CPU_THREADS))  # likewise a bad cpu_threads
    batch = apply_global_batch(cfg)
    check_trainer_options(cfg.trainer, batch.devices)  # Trainer options that cannot work
    check_training_config(cfg)  # values that would fail later (inside a step, a loader) or train nothing
    return batch


def prepare_process(cfg: DictConfig) -> None:
    """Process-wide settings of a run: offline wandb, quiet Lightning, host memory, the seed."""
    offline_by_default(cfg)
    quiet_lightning()
    if cfg.get("keep_freed_memory", True) and _trains_on_cpu(cfg):
        keep_freed_memory()  # measured to help CPU training only (docs/performance.md)
    L.seed_everything(cfg.seed, workers=True)


def build_run(cfg: DictConfig, batch: GlobalBatch) -> TrainingRun:
    """The data module, the LightningModule, the callbacks, loggers and Trainer of ``cfg``.
    Everything the user gave (resume checkpoint, data) is checked before the loggers and run files
    are created."""
    output_dir = Path(cfg.paths.output_dir)
    run_config = OmegaConf.to_container(cfg, resolve=True)
    datamodule = instantiate_reporting_user_errors(cfg.data)
    module = build_module(cfg, run_config)
    ckpt_path = resolve_ckpt_path(
        cfg.get("ckpt_path"),
        cfg.paths.log_dir,
        cfg.task_name,
        module.net.config.to_dict(),
        run_config.get("loss"),
        run_config,
    )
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
    # The weights the run starts from (the seed's untrained network, or model.init_weights), for the
    # test table's baseline row (test_baselines).
    initial_weights = copy.deepcopy(module.net.state_dict()) if cfg.get("test_baselines") else None
    return TrainingRun(
        cfg, output_dir, datamodule, module, trainer, ckpt_path, record_callback, monitor, initial_weights
    )


def record_start(run: TrainingRun, batch: GlobalBatch) -> None:
    """Print how the batch is split, what trains and on which schedule; write the resolved
    config.yaml into the run folder."""
    print("\n".join(startup_lines(batch, run.cfg)))
    choices = hydra_choices()
    if (notice := schedule_notice(run.cfg, choices.get("schedule"), choices.get("data"))) is not None:
        print(notice)
    write_text_atomic(run.output_dir / "config.yaml", OmegaConf.to_yaml(run.cfg, resolve=True))


def fit(run: TrainingRun) -> None:
    """``trainer.fit`` (resuming from ``run.ckpt_path``); a diverged run's error names the
    checkpoints it wrote before diverging."""
    try:
        run.trainer.fit(run.module, datamodule=run.datamodule, ckpt_path=run.ckpt_path)
    except TrainingDiverged as error:
        saver = run.trainer.checkpoint_callback
        folder = (
            Path(saver.dirpath)
            if saver is not None and getattr(saver, "dirpath", None)
            else run.output_dir / "checkpoints"
        )
        raise TrainingDiverged(f"{error}; {checkpoints_written(folder)}") from error


def initial_weights_label(init_weights: str | None, seed: int) -> str:
    """The test table's row of the weights the run started from: the seed's untrained network, or
    the checkpoint that ``model.init_weights`` loaded (what a fine-tuned model is compared with)."""
    if init_weights:
        return f"initial weights ({Path(init_weights).name}, before fine-tuning)"
    return f"untrained network (seed {seed})"


def evaluate_test_split(run: TrainingRun) -> CheckpointTestResults:
    """The data's test split through the best checkpoint (the final weights where none was
    saved), then, with ``test_baselines``, through the weights the run started from (the seed's
    untrained network, or ``model.init_weights``); with ``constant_baseline``, a constant depth on
    the same frames; with ``calibrate``, the best checkpoint calibrated on the validation split."""
    cfg, trainer = run.cfg, run.trainer
    best = run.best_checkpoint
    results = trainer.test(run.module, datamodule=run.datamodule, ckpt_path=best or None, verbose=False)
    metrics = plain_metrics(results[0] if results else {}, prefix="test/")
    label = f"{cfg.task_name} ({cfg.loss.uncertainty_mode}), {best_label(best)}"
    table = {label: metrics}
    if cfg.get("calibrate") and best:
        table.update(test_calibrated(run, best, label))
    if cfg.get("test_baselines"):
        run.module.net.load_state_dict(run.initial_weights)
        results = trainer.test(run.module, datamodule=run.datamodule, verbose=False)
        table[initial_weights_label(run.module.init_weights, cfg.seed)] = plain_metrics(
            results[0] if results else {}, prefix="test/"
        )
    if cfg.get("constant_baseline"):
        dataset = run.datamodule.test_dataset
        frames = test_frame_count(cfg.trainer.get("limit_test_batches"), len(dataset))
        constant = constant_depth_baseline(stream_depths(dataset, frames), EvaluationRules.of_source(dataset.source))
        if constant.get("AbsRel") is not None:
            table[constant_label(constant["depth_m"])] = {k: v for k, v in constant.items() if k != "depth_m"}
    return CheckpointTestResults(metrics, table)


def test_frame_count(limit: float | int | None, total: int) -> int:
    """The test frames Lightning streams under ``trainer.limit_test_batches`` (batches of one frame)."""
    if limit is None:
        return total
    if isinstance(limit, int) and not isinstance(limit, bool):
        return min(total, limit)
    return min(total, int(total * float(limit)))


def test_calibrated(run: TrainingRun, best: str, label: str) -> dict[str, dict[str, float]]:
    """``calibrate=true``: fit the best checkpoint's calibration on the validation split, write
    ``<best>.calibrated.ckpt`` and test it (one process only: under DDP, run eval.py calibrate=true)."""
    if run.trainer.world_size > 1:
        print(f"calibrate=true is skipped under DDP: run python eval.py calibrate=true ckpt_path={best}")
        return {}
    options = run.cfg.get("calibration") or {}
    try:
        path, calibration = calibrate_best_checkpoint(
            best,
            run.datamodule,
            str(options.get("method", "monotone")),
            int(options.get("bins", 10)),
            run.module.val_protocol.ause_stride,
        )
    except ValueError as error:  # too few validation pixels: the run's results stand, without a calibration
        print(f"calibrate=true: no calibration written ({error})")
        return {}
    print(f"calibrated on the validation split: {path}")
    run.module.net.set_uncertainty_calibration(calibration)
    try:
        results = run.trainer.test(run.module, datamodule=run.datamodule, ckpt_path=best, verbose=False)
    finally:
        run.module.net.set_uncertainty_calibration(None)
    return {f"{label}, calibrated on validation": plain_metrics(results[0] if results else {}, prefix="test/")}


def write_test_results(run: TrainingRun, results: CheckpointTestResults) -> None:
    """Print the test table; write test_metrics.json, test_baselines.json (with
    ``test_baselines``) and test_metrics.md into the run folder."""
    cfg = run.cfg
    print_table(results.table, title=f"Test metrics on {cfg.data.get('test_split')}")
    write_json(run.output_dir / "test_metrics.json", results.metrics)
    if cfg.get("test_baselines"):
        write_json(run.output_dir / "test_baselines.json", results.table)
    write_text_atomic(run.output_dir / "test_metrics.md", markdown_table(results.table))


def finish(run: TrainingRun, metrics: dict[str, float]) -> TrainingResult:
    """Say where the run's files are, give the loggers the hparam metrics, return the result."""
    trainer = run.trainer
    if run.is_main:
        print(f"checkpoints: {run.output_dir / 'checkpoints'}")
        if best_path := run.best_checkpoint:
            print(f"best checkpoint: {best_path}")
        print(f"logs and config: {run.output_dir}")
    callback = trainer.checkpoint_callback
    score = getattr(callback, "best_model_score", None) if callback else None
    best_score = float(score) if score is not None else None
    # The hparam metrics' values (TensorBoard's HPARAMS tab), where the loggers got the record: not
    # in the parent of ddp_spawn's processes, whose loggers would open new folders.
    if run.is_main and run.record_callback.delivered and trainer.loggers:
        finish_loggers(trainer.loggers, hparam_metrics(metrics, best_score, run.monitor), trainer.global_step)
    return TrainingResult(metrics, best_score, (callback.best_model_path or None) if callback else None)
