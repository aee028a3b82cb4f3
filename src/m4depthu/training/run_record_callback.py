"""Delivers a run's record (:mod:`m4depthu.training.run_record`) at the start of fit."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import lightning as L

from m4depthu.loggers import log_hyperparams
from m4depthu.result_files import write_json
from m4depthu.training.run_record import build_run_record

#: The record's file in the run's output folder.
RUN_RECORD_FILE = "run_record.json"


class RunRecordCallback(L.Callback):
    """At fit start, in every process once the strategy has set up its devices (so that a forking
    strategy finds CUDA untouched and the GPU names are those of the process that trains): builds
    the record, keeps it on the module (``run_record``, stored in checkpoints by
    ``M4DepthULitModule.on_save_checkpoint``) and, on global rank 0, gives it to every logger
    (``metric_names``: TensorBoard's hparam metrics, see ``m4depthu.loggers.log_hyperparams``) and
    writes ``<output_dir>/run_record.json``.

    Args:
        run_config: the resolved configuration as plain containers.
        output_dir: the run's folder.
        metric_names: the hparam metrics declared to TensorBoard.
    """

    def __init__(
        self, run_config: Mapping[str, Any] | None, output_dir: str | Path, metric_names: Iterable[str] = ()
    ) -> None:
        self.run_config = run_config
        self.output_dir = Path(output_dir)
        self.metric_names = list(metric_names)
        self.record: dict[str, Any] | None = None
        self.delivered = False  # to this process's loggers

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.record = build_run_record(self.run_config, getattr(pl_module, "net", pl_module), trainer.world_size)
        pl_module.run_record = self.record
        if trainer.is_global_zero:
            log_hyperparams(trainer.loggers, self.record, self.metric_names)
            write_json(self.output_dir / RUN_RECORD_FILE, self.record)
            self.delivered = True
